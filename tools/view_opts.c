/* view_opts.c - the shared scene, camera and render flags of kdrender, kdview and kdrender-mpi;
 * see view_opts.h. */
#define _POSIX_C_SOURCE 200809L
#include "view_opts.h"
#include "cli.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

#define SAY(err, ...) do { if (err) fprintf(err, __VA_ARGS__); } while (0)

void view_opts_init(view_opts *o, const char *prog, long width, long height, long max_size)
{
    memset(o, 0, sizeof *o);
    o->prog = prog;
    o->width = width;
    o->height = height;
    o->max_size = max_size;
    o->up[1] = 1;
    o->fov = 45;
    o->attenuation[0] = 1;
}

/* Split s at ':' into at most max fields (in place). */
static int split(char *s, char **fields, int max)
{
    int n = 0;
    char *save = NULL;
    for (char *tok = strtok_r(s, ":", &save); tok && n < max; tok = strtok_r(NULL, ":", &save)) fields[n++] = tok;
    return n;
}

static bool parse_light(const char *spec, kdrt_light *l)
{
    char buf[512];
    if (strlen(spec) >= sizeof buf) return false;
    strcpy(buf, spec);
    char *f[8];
    int n = split(buf, f, 8);
    if (n < 2) return false;
    kdrt_light_init(l);
    int next;
    if (!strcmp(f[0], "point")) {
        l->type = KDRT_LIGHT_POINT;
        if (!cli_parse_floats(f[1], l->position, 3)) return false;
        next = 2;
    } else if (!strcmp(f[0], "spot")) {
        l->type = KDRT_LIGHT_SPOT;
        if (n < 3 || !cli_parse_floats(f[1], l->position, 3) || !cli_parse_floats(f[2], l->direction, 3))
            return false;
        next = 3;
        if (n > next) {
            float deg;
            if (!cli_parse_float(f[next], 0.01f, 90.0f, &deg)) return false;
            l->cone_angle = deg * 3.14159265f / 180.0f;   /* half angle */
            next++;
        }
    } else if (!strcmp(f[0], "area")) {
        l->type = KDRT_LIGHT_AREA;
        if (n < 4 || !cli_parse_floats(f[1], l->position, 3) || !cli_parse_floats(f[2], l->edge_u, 3) ||
            !cli_parse_floats(f[3], l->edge_v, 3))
            return false;
        next = 4;
    } else {
        return false;
    }
    if (n > next && !cli_parse_floats(f[next++], l->color, 3)) return false;
    if (n > next && !cli_parse_float(f[next++], 0.0f, 1e30f, &l->intensity)) return false;
    return n == next;
}

/* Apply the fields f[1..n) ("key=value") to *mat. Returns false on bad syntax. */
static bool apply_fields(kdrt_material *mat, char **f, int n)
{
    for (int k = 1; k < n; k++) {
        char *eq = strchr(f[k], '=');
        if (!eq) return false;
        *eq = '\0';
        const char *key = f[k], *val = eq + 1;
        float *rgb = !strcmp(key, "kd") ? mat->diffuse : !strcmp(key, "ka") ? mat->ambient
                   : !strcmp(key, "ks") ? mat->specular : !strcmp(key, "ke") ? mat->emission : NULL;
        float x;
        bool ok = true;
        if (rgb) ok = cli_parse_floats(val, rgb, 3);
        else if (!strcmp(key, "ns")) ok = cli_parse_float(val, 0, 1e6f, &mat->shininess);
        else if (!strcmp(key, "reflect")) ok = cli_parse_float(val, 0, 1, &mat->reflectivity);
        else if (!strcmp(key, "transparency")) ok = cli_parse_float(val, 0, 1, &mat->transparency);
        else if (!strcmp(key, "ior")) ok = cli_parse_float(val, 0.01f, 100, &mat->ior);
        else if (!strcmp(key, "illum")) {
            ok = cli_parse_float(val, 0, 9, &x) && x == floorf(x);
            mat->illum = (int32_t)x;
        } else ok = false;
        *eq = '=';
        if (!ok) return false;
    }
    return true;
}

/* Apply "NAME:key=value:..." to the matching materials: those named NAME, every one for "*";
 * "*" and "default" also change the default material (triangles without one: every triangle
 * of a scene without materials). Returns 0 ok, 1 bad syntax, 2 no such material. */
static int apply_material(kdrt_scene *scene, const char *spec)
{
    char buf[512];
    if (strlen(spec) >= sizeof buf) return 1;
    strcpy(buf, spec);
    char *f[16];
    int n = split(buf, f, 16);
    if (n < 2) return 1;
    kdrt_scene_info si;
    kdrt_scene_get_info(scene, &si);
    int matched = 0;
    for (uint32_t m = 0; m < si.material_count; m++) {
        const char *name = kdrt_scene_material_name(scene, m);
        if (strcmp(f[0], "*") && (!name || strcmp(name, f[0]))) continue;
        kdrt_material mat;
        kdrt_scene_get_material(scene, m, &mat);
        if (!apply_fields(&mat, f, n)) return 1;
        if (kdrt_scene_set_material(scene, m, &mat) != KDRT_OK) return 1;
        matched++;
    }
    if (!strcmp(f[0], "*") || !strcmp(f[0], "default")) {
        kdrt_material mat;
        kdrt_scene_get_default_material(scene, &mat);
        if (!apply_fields(&mat, f, n)) return 1;
        if (kdrt_scene_set_default_material(scene, &mat) != KDRT_OK) return 1;
        matched++;
    }
    return matched ? 0 : 2;
}

static bool parse_size(const char *v, long max, long *width, long *height)
{
    const char *x = strchr(v, 'x');
    char wbuf[32];
    if (!x || (size_t)(x - v) >= sizeof wbuf) return false;
    memcpy(wbuf, v, (size_t)(x - v));
    wbuf[x - v] = '\0';
    long w, h;
    if (!cli_parse_long(wbuf, 1, max, &w) || !cli_parse_long(x + 1, 1, max, &h)) return false;
    *width = w;
    *height = h;
    return true;
}

static bool parse_aa(const char *v, bool full, kdrt_render_options *ro)
{
    long n;
    if (!strcmp(v, "off")) ro->aa_mode = KDRT_AA_OFF;
    else if (!strcmp(v, "adaptive")) ro->aa_mode = KDRT_AA_ADAPTIVE;
    else if (full && !strcmp(v, "jitter")) ro->aa_mode = KDRT_AA_JITTER;
    else if (full && !strncmp(v, "jitter:", 7) && cli_parse_long(v + 7, 1, 64, &n)) {
        ro->aa_mode = KDRT_AA_JITTER;
        ro->aa_grid = (uint32_t)n;
    } else if (full && cli_parse_long(v, 1, 64, &n)) {
        ro->aa_mode = n == 1 ? KDRT_AA_OFF : KDRT_AA_UNIFORM;
        ro->aa_grid = (uint32_t)n;
    } else return false;
    return true;
}

static bool parse_schedule(const char *v, kdrt_render_options *ro)
{
    const char *comma = strchr(v, ',');
    size_t len = comma ? (size_t)(comma - v) : strlen(v);
    long n;
    if (len == 6 && !strncmp(v, "static", 6)) ro->schedule = KDRT_SCHEDULE_STATIC;
    else if (len == 7 && !strncmp(v, "dynamic", 7)) ro->schedule = KDRT_SCHEDULE_DYNAMIC;
    else if (len == 6 && !strncmp(v, "guided", 6)) ro->schedule = KDRT_SCHEDULE_GUIDED;
    else return false;
    if (comma) {
        if (!cli_parse_long(comma + 1, 1, 1 << 20, &n)) return false;
        ro->chunk = (uint32_t)n;
    }
    return true;
}

/* A long in [min, max] into a uint32_t / int32_t / uint64_t field. */
static bool parse_u32(const char *v, long min, long max, uint32_t *out)
{
    long n;
    if (!cli_parse_long(v, min, max, &n)) return false;
    *out = (uint32_t)n;
    return true;
}

int view_opts_parse(view_opts *o, kdrt_render_options *ro, unsigned groups, int argc, char **argv, int *i,
                    const char **value, FILE *err)
{
    const char *a = argv[*i];
    *value = NULL;
    /* Flags without a value. */
    if ((groups & VO_SHADING) && !strcmp(a, "--no-shadows")) {
        ro->shadows = 0;
        return 1;
    }
    static const struct { unsigned group; const char *name; } valued[] = {
        {VO_SIZE, "--size"}, {VO_CAMERA, "--eye"}, {VO_CAMERA, "--look-at"}, {VO_CAMERA, "--up"},
        {VO_CAMERA, "--fov"}, {VO_CAMERA, "--view"}, {VO_CAMERA, "--orbit"}, {VO_LIGHTS, "--light"},
        {VO_LIGHTS, "--attenuation"}, {VO_LIGHTS, "--area-samples"}, {VO_MATERIALS, "--material"},
        {VO_SHADING, "--max-depth"}, {VO_SHADING, "--min-contribution"}, {VO_SHADING, "--ambient"},
        {VO_SHADING, "--background"},
        {VO_SHADING, "--threads"}, {VO_AA | VO_AA_BASIC, "--aa"}, {VO_AA, "--aa-threshold"},
        {VO_AA, "--aa-depth"}, {VO_SCHEDULE, "--schedule"}, {VO_TILES, "--tile"}, {VO_TILES, "--seed"},
    };
    const char *name = NULL, *v = NULL;
    for (size_t k = 0; k < sizeof valued / sizeof valued[0] && !name; k++) {
        if (!(groups & valued[k].group)) continue;
        int r = cli_option_value(argc, argv, i, valued[k].name, &v);
        if (r < 0) return -1;
        if (r > 0) name = valued[k].name;
    }
    if (!name) return 0;
    *value = v;
    bool ok = true;
    if (!strcmp(name, "--size")) {
        ok = parse_size(v, o->max_size, &o->width, &o->height);
    } else if (!strcmp(name, "--eye")) {
        ok = o->have_eye = cli_parse_floats(v, o->eye, 3);
    } else if (!strcmp(name, "--look-at")) {
        ok = o->have_look = cli_parse_floats(v, o->look, 3);
    } else if (!strcmp(name, "--up")) {
        ok = cli_parse_floats(v, o->up, 3);
    } else if (!strcmp(name, "--fov")) {
        ok = cli_parse_float(v, 0.01f, 179.99f, &o->fov);
    } else if (!strcmp(name, "--view")) {
        ok = o->fit = !strcmp(v, "fit");
    } else if (!strcmp(name, "--orbit")) {
        ok = o->have_orbit = cli_parse_floats(v, o->orbit, 2);
    } else if (!strcmp(name, "--light")) {
        kdrt_light l;
        if (!parse_light(v, &l)) return -2;
        if (o->nlights == VIEW_OPTS_MAX_LIGHTS) {
            SAY(err, "%s: at most %d --light options\n", o->prog, VIEW_OPTS_MAX_LIGHTS);
            return -3;
        }
        o->lights[o->nlights++] = v;
    } else if (!strcmp(name, "--attenuation")) {
        float *t = o->attenuation;
        ok = cli_parse_floats(v, t, 3) && t[0] >= 0 && t[1] >= 0 && t[2] >= 0 && t[0] + t[1] + t[2] > 0;
    } else if (!strcmp(name, "--area-samples")) {
        ok = parse_u32(v, 1, 4096, &ro->area_light_samples);
    } else if (!strcmp(name, "--material")) {
        /* checked against the scene's materials once it is loaded */
        if (o->nmaterials == VIEW_OPTS_MAX_MATERIALS) {
            SAY(err, "%s: at most %d --material options\n", o->prog, VIEW_OPTS_MAX_MATERIALS);
            return -3;
        }
        o->materials[o->nmaterials++] = v;
    } else if (!strcmp(name, "--max-depth")) {
        ok = parse_u32(v, 0, 64, &ro->max_depth);
    } else if (!strcmp(name, "--min-contribution")) {
        ok = cli_parse_float(v, 0, 1e6f, &ro->min_contribution);
    } else if (!strcmp(name, "--ambient")) {
        ok = cli_parse_floats(v, ro->ambient, 3);
    } else if (!strcmp(name, "--background")) {
        ok = cli_parse_floats(v, ro->background, 3);
    } else if (!strcmp(name, "--threads")) {
        long n;
        ok = cli_parse_long(v, 0, 1024, &n);
        if (ok) ro->threads = (int32_t)n;
    } else if (!strcmp(name, "--aa")) {
        ok = parse_aa(v, (groups & VO_AA) != 0, ro);
    } else if (!strcmp(name, "--aa-threshold")) {
        ok = cli_parse_float(v, 0, 1e6f, &ro->aa_threshold);
    } else if (!strcmp(name, "--aa-depth")) {
        ok = parse_u32(v, 0, 8, &ro->aa_max_depth);
    } else if (!strcmp(name, "--schedule")) {
        ok = parse_schedule(v, ro);
    } else if (!strcmp(name, "--tile")) {
        ok = parse_u32(v, 1, 1024, &ro->tile_size);
    } else if (!strcmp(name, "--seed")) {
        long n;
        ok = cli_parse_long(v, 0, 0x7fffffffL, &n);
        if (ok) ro->seed = (uint64_t)n;
    }
    return ok ? 1 : -2;
}

int view_opts_check(const view_opts *o, FILE *err)
{
    if (o->have_eye != o->have_look && !o->fit) {
        SAY(err, "%s: give both --eye and --look-at, or --view fit\n", o->prog);
        return 1;
    }
    return 0;
}

int view_opts_apply_scene(const view_opts *o, kdrt_scene *scene, FILE *err)
{
    for (int k = 0; k < o->nmaterials; k++) {
        int r = apply_material(scene, o->materials[k]);
        if (r) {
            SAY(err, "%s: --material '%s': %s\n", o->prog, o->materials[k],
                r == 2 ? "no material of that name in the scene" : "bad syntax (see --help)");
            return 1;
        }
    }
    for (int k = 0; k < o->nlights; k++) {
        kdrt_light l;
        parse_light(o->lights[k], &l);
        memcpy(l.attenuation, o->attenuation, sizeof l.attenuation);
        if (kdrt_scene_add_light(scene, &l, NULL) != KDRT_OK) {
            SAY(err, "%s: --light %s: %s\n", o->prog, o->lights[k], kdrt_last_error());
            return 1;
        }
    }
    return 0;
}

int view_opts_camera(const view_opts *o, kdrt_scene *scene, const char *input, kdrt_camera **out, FILE *err)
{
    *out = NULL;
    bool fitted = !o->have_eye || o->fit;
    float eye[3], look[3];
    memcpy(eye, o->eye, sizeof eye);
    memcpy(look, o->look, sizeof look);
    if (fitted) {
        kdrt_scene_info si;
        kdrt_scene_get_info(scene, &si);
        if (si.triangle_count == 0) {
            SAY(err, "%s: %s: the scene has no triangles\n", o->prog, input);
            return 2;
        }
        if (!o->have_eye) {
            /* from +z and a little above the centre; the distance comes from the fit */
            float d[3] = {0, 0.35f, 1};
            for (int i = 0; i < 3; i++) look[i] = 0.5f * (si.bounds_min[i] + si.bounds_max[i]);
            for (int i = 0; i < 3; i++) eye[i] = look[i] + d[i];
        }
    }
    kdrt_camera *cam = NULL;
    if (kdrt_camera_create(eye, look, o->up, o->fov, (uint32_t)o->width, (uint32_t)o->height, &cam) != KDRT_OK ||
        (fitted && kdrt_camera_fit_scene(cam, scene) != KDRT_OK)) {
        SAY(err, "%s: %s\n", o->prog, kdrt_last_error());   /* the message starts with "camera:" */
        kdrt_camera_release(cam);
        return 1;
    }
    /* A negative angle orbits the other way (the library negates it exactly). */
    if (o->have_orbit && (kdrt_camera_orbit(cam, NULL, KDRT_DIRECTION_RIGHT, o->orbit[0]) != KDRT_OK ||
                          kdrt_camera_orbit(cam, NULL, KDRT_DIRECTION_UP, o->orbit[1]) != KDRT_OK)) {
        SAY(err, "%s: --orbit: %s\n", o->prog, kdrt_last_error());
        kdrt_camera_release(cam);
        return 1;
    }
    *out = cam;
    return 0;
}

void view_opts_usage(FILE *f, unsigned group, const view_opts *o)
{
    if (group & VO_SIZE)
        fprintf(f, "  --size WxH               image size (default %ldx%ld)\n", o->width, o->height);
    if (group & VO_CAMERA)
        fputs("  --eye X,Y,Z --look-at X,Y,Z --up X,Y,Z (default up 0,1,0)\n"
              "  --fov DEG                vertical field of view (default 45)\n"
              "  --view fit               look at the scene's centre from the eye direction (default\n"
              "                           direction from +z, slightly above) and fit it in view\n"
              "  --orbit YAW,PITCH        then orbit around the look-at point (degrees; positive yaw\n"
              "                           moves the camera right, positive pitch moves it up)\n", f);
    if (group & VO_LIGHTS)
        fputs("  --light point:X,Y,Z[:R,G,B[:INTENSITY]]\n"
              "  --light spot:X,Y,Z:DX,DY,DZ[:HALF_ANGLE_DEG[:R,G,B[:INTENSITY]]]\n"
              "  --light area:X,Y,Z:UX,UY,UZ:VX,VY,VZ[:R,G,B[:INTENSITY]]  (corner and two edges)\n"
              "  --attenuation A,B,C      fall-off 1/(A + B d + C d^2) of the --light lights (1,0,0)\n"
              "  --area-samples N         samples per area light, rounded to a square (default 16)\n", f);
    if (group & VO_MATERIALS)
        fputs("  --material NAME:KEY=VALUE[:KEY=VALUE...]  keys: kd, ka, ks, ke (R,G,B), ns,\n"
              "                           reflect, transparency, ior, illum; NAME '*' is every\n"
              "                           material, 'default' the one of triangles without one\n"
              "                           e.g. --material '*:kd=0.7,0.7,0.7:reflect=0.3'\n", f);
    if (group & VO_AA)
        fputs("  --aa off|adaptive|jitter[:N]|N   anti-aliasing: none (default), adaptive\n"
              "                           supersampling, jittered NxN (default 4x4), or uniform\n"
              "                           NxN stratified\n"
              "  --aa-threshold X         adaptive: colour difference that splits (default 0.1)\n"
              "  --aa-depth N             adaptive: maximum subdivision depth (default 2)\n", f);
    else if (group & VO_AA_BASIC)
        fputs("  --aa off|adaptive        adaptive supersampling of each finished frame (default off)\n", f);
    if (group & VO_SHADING)
        fputs("  --max-depth N            reflection/refraction recursion depth (default 5)\n"
              "  --min-contribution X     stop a reflection/refraction path whose weight falls\n"
              "                           below X (default 1/256 = 0.0039)\n"
              "  --no-shadows             do not trace shadow rays\n"
              "  --ambient R,G,B          ambient light (default 0.1,0.1,0.1)\n"
              "  --background R,G,B       colour of rays that leave the scene (default 0,0,0)\n"
              "  --threads N              0 = all cores (default); the image does not depend on it\n", f);
    if (group & VO_SCHEDULE)
        fputs("  --schedule static|dynamic|guided[,CHUNK]   OpenMP schedule of the tiles (dynamic)\n", f);
    if (group & VO_TILES)
        fputs("  --tile N                 tile edge in pixels (default 16)\n"
              "  --seed N                 seed of jitter and area-light sampling (default 0)\n", f);
}
