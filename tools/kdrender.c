/* kdrender - render an OBJ scene or a .kdtree file to PNG, PPM or PFM with the Whitted renderer.
 * A thin main() over include/kdrt.h.
 *
 * Exit codes (also in --help):
 *   0  success
 *   1  usage error (unknown option, bad value, missing argument)
 *   2  input error: the scene or .kdtree cannot be read, parsed or verified
 *   3  output error: the image cannot be written
 *   5  other failure (out of memory, render error) */
#include "cli.h"
#include "kdrt.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <errno.h>
#include <limits.h>
#include <unistd.h>

enum { EXIT_USAGE = 1, EXIT_INPUT = 2, EXIT_OUTPUT = 3, EXIT_OTHER = 5 };

#define MAX_LIGHTS 64
#define MAX_MATERIALS 64

static void usage(FILE *f)
{
    fprintf(f,
            "usage: kdrender INPUT(.obj|.obj.gz|.kdtree) -o OUTPUT(.png|.ppm|.pfm) [options]\n"
            "\n"
            "Ray trace a scene (Phong shading, shadows, reflection, refraction) and write an image.\n"
            "\n"
            "image:\n"
            "  -o, --output FILE        .png / .ppm (8-bit sRGB) or .pfm (linear float), by extension\n"
            "  --size WxH               image size (default 640x480)\n"
            "camera (default: --view fit):\n"
            "  --eye X,Y,Z --look-at X,Y,Z --up X,Y,Z (default up 0,1,0)\n"
            "  --fov DEG                vertical field of view (default 45)\n"
            "  --view fit               look at the scene's centre from the eye direction (default\n"
            "                           direction from +z, slightly above) and fit it in view\n"
            "  --orbit YAW,PITCH        then orbit around the look-at point (degrees; positive yaw\n"
            "                           moves the camera right, positive pitch moves it up)\n"
            "  --frames N               render N frames orbiting 360/N degrees each around the\n"
            "                           look-at point, written as NAME_0001.EXT, NAME_0002.EXT, ...\n"
            "lights (repeatable; the scene's own lights are kept; with no lights at all the scene's\n"
            "emissive triangles are area lights, else a headlight above the eye is used):\n"
            "  --light point:X,Y,Z[:R,G,B[:INTENSITY]]\n"
            "  --light spot:X,Y,Z:DX,DY,DZ[:HALF_ANGLE_DEG[:R,G,B[:INTENSITY]]]\n"
            "  --light area:X,Y,Z:UX,UY,UZ:VX,VY,VZ[:R,G,B[:INTENSITY]]  (corner and two edges)\n"
            "  --attenuation A,B,C      fall-off 1/(A + B d + C d^2) of the --light lights (1,0,0)\n"
            "  --area-samples N         samples per area light, rounded to a square (default 16)\n"
            "materials (repeatable; NAME is a material name from the MTL file, or * for all):\n"
            "  --material NAME:KEY=VALUE[:KEY=VALUE...]  keys: kd, ka, ks, ke (R,G,B), ns,\n"
            "                           reflect, transparency, ior, illum\n"
            "                           e.g. --material '*:kd=0.7,0.7,0.7:reflect=0.3'\n"
            "rendering:\n"
            "  --aa off|adaptive|jitter|N   anti-aliasing: none (default), adaptive supersampling,\n"
            "                           jittered 4x4, or uniform NxN stratified\n"
            "  --aa-threshold X         adaptive: colour difference that splits (default 0.1)\n"
            "  --aa-depth N             adaptive: maximum subdivision depth (default 2)\n"
            "  --max-depth N            reflection/refraction recursion depth (default 5)\n"
            "  --no-shadows             do not trace shadow rays\n"
            "  --ambient R,G,B          ambient light (default 0.1,0.1,0.1)\n"
            "  --background R,G,B       colour of rays that leave the scene (default 0,0,0)\n"
            "  --threads N              0 = all cores (default); the image does not depend on it\n"
            "  --schedule static|dynamic|guided[,CHUNK]   OpenMP schedule of the tiles (dynamic)\n"
            "  --tile N                 tile edge in pixels (default 16)\n"
            "  --seed N                 seed of jitter and area-light sampling (default 0)\n"
            "output:\n"
            "  --stats                  print time, rays per kind and Mrays/s\n"
            "  --json                   print the same as JSON on stdout\n"
            "  -q, --quiet              no progress bar, no summary\n"
            "  -h, --help, --version\n"
            "\n"
            "exit status: 0 ok, 1 usage error, 2 input error (missing or malformed scene),\n"
            "3 output error (image not writable), 5 other failure\n");
}

static int fail(int code, const char *what)
{
    fprintf(stderr, "kdrender: %s%s%s\n", what ? what : "", what ? ": " : "", kdrt_last_error());
    return code;
}

/* "x,y,z" -> n floats; false on junk. */
static bool parse_floats(const char *s, float *out, int n)
{
    char buf[256];
    if (strlen(s) >= sizeof buf) return false;
    strcpy(buf, s);
    char *save = NULL, *tok = strtok_r(buf, ",", &save);
    for (int i = 0; i < n; i++) {
        if (!tok || !cli_parse_float(tok, -1e30f, 1e30f, &out[i])) return false;
        tok = strtok_r(NULL, ",", &save);
    }
    return tok == NULL;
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
        if (!parse_floats(f[1], l->position, 3)) return false;
        next = 2;
    } else if (!strcmp(f[0], "spot")) {
        l->type = KDRT_LIGHT_SPOT;
        if (n < 3 || !parse_floats(f[1], l->position, 3) || !parse_floats(f[2], l->direction, 3)) return false;
        next = 3;
        if (n > next) {
            float deg;
            if (!cli_parse_float(f[next], 0.01f, 90.0f, &deg)) return false;
            l->cone_angle = deg * 3.14159265f / 180.0f;   /* half angle */
            next++;
        }
    } else if (!strcmp(f[0], "area")) {
        l->type = KDRT_LIGHT_AREA;
        if (n < 4 || !parse_floats(f[1], l->position, 3) || !parse_floats(f[2], l->edge_u, 3) ||
            !parse_floats(f[3], l->edge_v, 3))
            return false;
        next = 4;
    } else {
        return false;
    }
    if (n > next && !parse_floats(f[next++], l->color, 3)) return false;
    if (n > next && !cli_parse_float(f[next++], 0.0f, 1e30f, &l->intensity)) return false;
    return n == next;
}

/* Apply "NAME:key=value:..." to the matching materials. Returns 0 ok, 1 bad syntax, 2 no such
 * material. */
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
        for (int k = 1; k < n; k++) {
            char *eq = strchr(f[k], '=');
            if (!eq) return 1;
            *eq = '\0';
            const char *key = f[k], *val = eq + 1;
            float *rgb = !strcmp(key, "kd") ? mat.diffuse : !strcmp(key, "ka") ? mat.ambient
                       : !strcmp(key, "ks") ? mat.specular : !strcmp(key, "ke") ? mat.emission : NULL;
            float x;
            bool ok = true;
            if (rgb) ok = parse_floats(val, rgb, 3);
            else if (!strcmp(key, "ns")) ok = cli_parse_float(val, 0, 1e6f, &mat.shininess);
            else if (!strcmp(key, "reflect")) ok = cli_parse_float(val, 0, 1, &mat.reflectivity);
            else if (!strcmp(key, "transparency")) ok = cli_parse_float(val, 0, 1, &mat.transparency);
            else if (!strcmp(key, "ior")) ok = cli_parse_float(val, 0.01f, 100, &mat.ior);
            else if (!strcmp(key, "illum")) {
                ok = cli_parse_float(val, 0, 9, &x) && x == floorf(x);
                mat.illum = (int32_t)x;
            } else ok = false;
            *eq = '=';
            if (!ok) return 1;
        }
        if (kdrt_scene_set_material(scene, m, &mat) != KDRT_OK) return 1;
        matched++;
    }
    return matched ? 0 : 2;
}

static bool ends_with(const char *s, const char *suffix)
{
    size_t a = strlen(s), b = strlen(suffix);
    return a >= b && !strcasecmp(s + a - b, suffix);
}

/* name.png, frame 3 -> name_0003.png */
static void frame_path(const char *out, int frame, char *buf, size_t size)
{
    const char *dot = strrchr(out, '.');
    const char *slash = strrchr(out, '/');
    if (!dot || (slash && dot < slash)) dot = out + strlen(out);
    snprintf(buf, size, "%.*s_%04d%s", (int)(dot - out), out, frame, dot);
}

static void add_stats(kdrt_render_stats *sum, const kdrt_render_stats *s)
{
    sum->primary_rays += s->primary_rays;
    sum->supersample_rays += s->supersample_rays;
    sum->shadow_rays += s->shadow_rays;
    sum->reflection_rays += s->reflection_rays;
    sum->refraction_rays += s->refraction_rays;
    sum->pixels_supersampled += s->pixels_supersampled;
}

/* Render one frame; with a progress bar in horizontal bands (bit-identical to one call). */
static kdrt_status render_frame(const kdrt_tree *tree, const kdrt_camera *cam, const kdrt_render_options *o,
                                uint32_t w, uint32_t h, float *img, cli_progress *bar, kdrt_render_stats *st)
{
    memset(st, 0, sizeof *st);
    double t0 = cli_now();
    kdrt_status s;
    if (!bar->enabled) {
        s = kdrt_render(tree, cam, o, img, st);
    } else {
        uint32_t band = 32;
        s = KDRT_OK;
        for (uint32_t y = 0; y < h && s == KDRT_OK; y += band) {
            uint32_t bh = h - y < band ? h - y : band;
            kdrt_render_stats bs;
            s = kdrt_render_tile(tree, cam, o, 0, y, w, bh, img + 3 * (size_t)y * w, &bs);
            add_stats(st, &bs);
            cli_progress_update(bar, (double)(y + bh) / h);
        }
        cli_progress_done(bar);
    }
    st->seconds = cli_now() - t0;
    double rays = (double)(st->primary_rays + st->supersample_rays + st->shadow_rays + st->reflection_rays +
                           st->refraction_rays);
    st->mrays_per_second = st->seconds > 0 ? rays / st->seconds * 1e-6 : 0;
    return s;
}

/* `kdrender --mpi ...` runs the distributed renderer, kdrender-mpi (tools/mpi/), which lives next
 * to this executable or on PATH; it accepts and ignores --mpi. The library itself stays MPI-free. */
static int exec_mpi(char **argv)
{
    char self[PATH_MAX], path[PATH_MAX + 32];
    ssize_t n = readlink("/proc/self/exe", self, sizeof self - 1);
    if (n > 0) {
        self[n] = '\0';
        char *slash = strrchr(self, '/');
        if (slash) {
            *slash = '\0';
            snprintf(path, sizeof path, "%s/mpi/kdrender-mpi", self);
            if (access(path, X_OK) == 0) execv(path, argv);
            snprintf(path, sizeof path, "%s/kdrender-mpi", self);
            if (access(path, X_OK) == 0) execv(path, argv);
        }
    }
    execvp("kdrender-mpi", argv);
    fprintf(stderr, "kdrender: --mpi needs kdrender-mpi (build with meson -Dmpi=enabled): %s\n",
            strerror(errno));
    return 1;
}

int main(int argc, char **argv)
{
    for (int i = 1; i < argc; i++)
        if (strcmp(argv[i], "--mpi") == 0) return exec_mpi(argv);
    const char *input = NULL, *output = NULL, *lights[MAX_LIGHTS], *materials[MAX_MATERIALS];
    int nlights = 0, nmaterials = 0;
    bool quiet = false, json = false, stats = false, have_eye = false, have_look = false, fit = false;
    bool have_orbit = false;
    float eye[3] = {0, 0, 0}, look[3] = {0, 0, 0}, up[3] = {0, 1, 0}, fov = 45, orbit[2] = {0, 0};
    float att[3] = {1, 0, 0};
    long width = 640, height = 480, frames = 0;
    kdrt_render_options opt;
    kdrt_render_options_init(&opt);
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = NULL;
        int r;
        long n;
        if (!strcmp(a, "-h") || !strcmp(a, "--help")) {
            usage(stdout);
            return 0;
        } else if (!strcmp(a, "--version")) {
            printf("kdrender (libkdrt) %s\n", kdrt_version_string());
            return 0;
        } else if (!strcmp(a, "-q") || !strcmp(a, "--quiet")) {
            quiet = true;
        } else if (!strcmp(a, "--json")) {
            json = true;
        } else if (!strcmp(a, "--stats")) {
            stats = true;
        } else if (!strcmp(a, "--no-shadows")) {
            opt.shadows = 0;
        } else if (!strcmp(a, "-o") || (r = cli_option_value(argc, argv, &i, "--output", &v)) != 0) {
            if (!strcmp(a, "-o")) {
                if (i + 1 >= argc) goto missing;
                v = argv[++i];
            } else if (r < 0) goto missing;
            output = v;
        } else if ((r = cli_option_value(argc, argv, &i, "--size", &v)) != 0) {
            if (r < 0) goto missing;
            char *x = strchr(v, 'x');
            if (!x) goto bad;
            char wbuf[32];
            if ((size_t)(x - v) >= sizeof wbuf) goto bad;
            memcpy(wbuf, v, (size_t)(x - v));
            wbuf[x - v] = '\0';
            if (!cli_parse_long(wbuf, 1, 65536, &width) || !cli_parse_long(x + 1, 1, 65536, &height)) goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--eye", &v)) != 0) {
            if (r < 0) goto missing;
            if (!parse_floats(v, eye, 3)) goto bad;
            have_eye = true;
        } else if ((r = cli_option_value(argc, argv, &i, "--look-at", &v)) != 0) {
            if (r < 0) goto missing;
            if (!parse_floats(v, look, 3)) goto bad;
            have_look = true;
        } else if ((r = cli_option_value(argc, argv, &i, "--up", &v)) != 0) {
            if (r < 0) goto missing;
            if (!parse_floats(v, up, 3)) goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--fov", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_float(v, 0.01f, 179.99f, &fov)) goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--view", &v)) != 0) {
            if (r < 0) goto missing;
            if (strcmp(v, "fit")) goto bad;
            fit = true;
        } else if ((r = cli_option_value(argc, argv, &i, "--orbit", &v)) != 0) {
            if (r < 0) goto missing;
            if (!parse_floats(v, orbit, 2)) goto bad;
            have_orbit = true;
        } else if ((r = cli_option_value(argc, argv, &i, "--frames", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 1, 100000, &frames)) goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--light", &v)) != 0) {
            if (r < 0) goto missing;
            kdrt_light l;
            if (!parse_light(v, &l)) goto bad;
            if (nlights == MAX_LIGHTS) {
                fprintf(stderr, "kdrender: at most %d --light options\n", MAX_LIGHTS);
                return EXIT_USAGE;
            }
            lights[nlights++] = v;
        } else if ((r = cli_option_value(argc, argv, &i, "--attenuation", &v)) != 0) {
            if (r < 0) goto missing;
            if (!parse_floats(v, att, 3) || att[0] < 0 || att[1] < 0 || att[2] < 0 || att[0] + att[1] + att[2] <= 0)
                goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--material", &v)) != 0) {
            if (r < 0) goto missing;
            if (nmaterials == MAX_MATERIALS) {
                fprintf(stderr, "kdrender: at most %d --material options\n", MAX_MATERIALS);
                return EXIT_USAGE;
            }
            materials[nmaterials++] = v;
        } else if ((r = cli_option_value(argc, argv, &i, "--area-samples", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 1, 4096, &n)) goto bad;
            opt.area_light_samples = (uint32_t)n;
        } else if ((r = cli_option_value(argc, argv, &i, "--aa", &v)) != 0) {
            if (r < 0) goto missing;
            if (!strcmp(v, "off")) opt.aa_mode = KDRT_AA_OFF;
            else if (!strcmp(v, "adaptive")) opt.aa_mode = KDRT_AA_ADAPTIVE;
            else if (!strcmp(v, "jitter")) opt.aa_mode = KDRT_AA_JITTER;
            else if (cli_parse_long(v, 1, 64, &n)) {
                opt.aa_mode = n == 1 ? KDRT_AA_OFF : KDRT_AA_UNIFORM;
                opt.aa_grid = (uint32_t)n;
            } else goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--aa-threshold", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_float(v, 0, 1e6f, &opt.aa_threshold)) goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--aa-depth", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 0, 8, &n)) goto bad;
            opt.aa_max_depth = (uint32_t)n;
        } else if ((r = cli_option_value(argc, argv, &i, "--max-depth", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 0, 64, &n)) goto bad;
            opt.max_depth = (uint32_t)n;
        } else if ((r = cli_option_value(argc, argv, &i, "--ambient", &v)) != 0) {
            if (r < 0) goto missing;
            if (!parse_floats(v, opt.ambient, 3)) goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--background", &v)) != 0) {
            if (r < 0) goto missing;
            if (!parse_floats(v, opt.background, 3)) goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--threads", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 0, 1024, &n)) goto bad;
            opt.threads = (int32_t)n;
        } else if ((r = cli_option_value(argc, argv, &i, "--schedule", &v)) != 0) {
            if (r < 0) goto missing;
            const char *comma = strchr(v, ',');
            size_t len = comma ? (size_t)(comma - v) : strlen(v);
            if (len == 6 && !strncmp(v, "static", 6)) opt.schedule = KDRT_SCHEDULE_STATIC;
            else if (len == 7 && !strncmp(v, "dynamic", 7)) opt.schedule = KDRT_SCHEDULE_DYNAMIC;
            else if (len == 6 && !strncmp(v, "guided", 6)) opt.schedule = KDRT_SCHEDULE_GUIDED;
            else goto bad;
            if (comma) {
                if (!cli_parse_long(comma + 1, 1, 1 << 20, &n)) goto bad;
                opt.chunk = (uint32_t)n;
            }
        } else if ((r = cli_option_value(argc, argv, &i, "--tile", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 1, 1024, &n)) goto bad;
            opt.tile_size = (uint32_t)n;
        } else if ((r = cli_option_value(argc, argv, &i, "--seed", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 0, 0x7fffffffL, &n)) goto bad;
            opt.seed = (uint64_t)n;
        } else if (a[0] == '-' && a[1] != '\0') {
            fprintf(stderr, "kdrender: unknown option '%s' (see kdrender --help)\n", a);
            return EXIT_USAGE;
        } else if (!input) {
            input = a;
        } else {
            fprintf(stderr, "kdrender: more than one input ('%s' and '%s')\n", input, a);
            return EXIT_USAGE;
        }
        continue;
    missing:
        fprintf(stderr, "kdrender: option '%s' needs a value\n", a);
        return EXIT_USAGE;
    bad:
        fprintf(stderr, "kdrender: bad value '%s' for %s (see kdrender --help)\n", v, a);
        return EXIT_USAGE;
    }
    if (!input) {
        fprintf(stderr, "kdrender: no input scene\n");
        usage(stderr);
        return EXIT_USAGE;
    }
    if (!output) {
        fprintf(stderr, "kdrender: no output image (-o OUTPUT.png)\n");
        return EXIT_USAGE;
    }
    if (!ends_with(output, ".png") && !ends_with(output, ".ppm") && !ends_with(output, ".pfm")) {
        fprintf(stderr, "kdrender: output '%s' must end in .png, .ppm or .pfm\n", output);
        return EXIT_USAGE;
    }
    if (have_eye != have_look && !fit) {
        fprintf(stderr, "kdrender: give both --eye and --look-at, or --view fit\n");
        return EXIT_USAGE;
    }

    /* Load. */
    double t0 = cli_now();
    kdrt_tree *tree = NULL;
    kdrt_status s;
    if (ends_with(input, ".kdtree")) {
        s = kdrt_tree_load(input, &tree);
        if (s != KDRT_OK) return fail(s == KDRT_ERR_OUT_OF_MEMORY ? EXIT_OTHER : EXIT_INPUT, NULL);
    } else {
        kdrt_scene *scene = NULL;
        s = kdrt_scene_load(input, NULL, &scene);
        if (s != KDRT_OK) return fail(s == KDRT_ERR_OUT_OF_MEMORY ? EXIT_OTHER : EXIT_INPUT, NULL);
        s = kdrt_tree_build(scene, NULL, &tree);
        kdrt_scene_release(scene);
        if (s != KDRT_OK) return fail(EXIT_OTHER, "building the kD-tree");
    }
    double t_load = cli_now() - t0;
    kdrt_scene *scene = kdrt_tree_scene(tree);
    kdrt_scene_info si;
    kdrt_scene_get_info(scene, &si);
    int code = 0;
    kdrt_camera *cam = NULL;
    float *img = NULL;
    for (int k = 0; k < nmaterials; k++) {
        int r = apply_material(scene, materials[k]);
        if (r) {
            fprintf(stderr, "kdrender: --material '%s': %s\n", materials[k],
                    r == 2 ? "no material of that name in the scene" : "bad syntax (see --help)");
            code = EXIT_USAGE;
            goto out;
        }
    }
    for (int k = 0; k < nlights; k++) {
        kdrt_light l;
        parse_light(lights[k], &l);
        memcpy(l.attenuation, att, sizeof att);
        if (kdrt_scene_add_light(scene, &l, NULL) != KDRT_OK) {
            code = fail(EXIT_USAGE, lights[k]);
            goto out;
        }
    }

    /* Camera: explicit, or fitted looking from +z and a little above. */
    if (!have_eye || fit) {
        if (si.triangle_count == 0) {
            fprintf(stderr, "kdrender: %s: the scene has no triangles\n", input);
            code = EXIT_INPUT;
            goto out;
        }
        if (!have_eye) {
            float c[3], d[3] = {0, 0.35f, 1};
            for (int i = 0; i < 3; i++) c[i] = 0.5f * (si.bounds_min[i] + si.bounds_max[i]);
            for (int i = 0; i < 3; i++) eye[i] = c[i] + d[i];
            memcpy(look, c, sizeof c);
        }
    }
    s = kdrt_camera_create(eye, look, up, fov, (uint32_t)width, (uint32_t)height, &cam);
    if (s != KDRT_OK) {
        code = fail(EXIT_USAGE, "camera");
        goto out;
    }
    if ((!have_eye || fit) && (s = kdrt_camera_fit_scene(cam, scene)) != KDRT_OK) {
        code = fail(EXIT_USAGE, "camera");
        goto out;
    }
    if (have_orbit) {
        if (kdrt_camera_orbit(cam, NULL, KDRT_DIRECTION_RIGHT, orbit[0]) != KDRT_OK ||
            kdrt_camera_orbit(cam, NULL, KDRT_DIRECTION_UP, orbit[1]) != KDRT_OK) {
            code = fail(EXIT_USAGE, "--orbit");
            goto out;
        }
    }

    img = malloc((size_t)width * (size_t)height * 3 * sizeof(float));
    if (!img) {
        fprintf(stderr, "kdrender: out of memory for a %ldx%ld image\n", width, height);
        code = EXIT_OTHER;
        goto out;
    }
    int nframes = frames > 0 ? (int)frames : 1;
    kdrt_render_stats total;
    memset(&total, 0, sizeof total);
    double render_seconds = 0;
    for (int f = 0; f < nframes; f++) {
        if (f > 0 && kdrt_camera_orbit(cam, NULL, KDRT_DIRECTION_RIGHT, 360.0f / (float)nframes) != KDRT_OK) {
            code = fail(EXIT_OTHER, "camera path");
            goto out;
        }
        cli_progress bar;
        cli_progress_init(&bar, frames > 0 ? "frame" : "rendering", quiet || json);
        kdrt_render_stats st;
        s = render_frame(tree, cam, &opt, (uint32_t)width, (uint32_t)height, img, &bar, &st);
        if (s != KDRT_OK) {
            code = fail(EXIT_OTHER, "render");
            goto out;
        }
        add_stats(&total, &st);
        render_seconds += st.seconds;
        char path[4096];
        if (frames > 0) frame_path(output, f + 1, path, sizeof path);
        else snprintf(path, sizeof path, "%s", output);
        if (kdrt_image_write(path, img, (uint32_t)width, (uint32_t)height, KDRT_IMAGE_AUTO) != KDRT_OK) {
            code = fail(EXIT_OUTPUT, NULL);
            goto out;
        }
        if (!quiet && !json && frames > 0) fprintf(stderr, "kdrender: wrote %s (%.3f s)\n", path, st.seconds);
    }
    uint64_t rays = total.primary_rays + total.supersample_rays + total.shadow_rays + total.reflection_rays +
                    total.refraction_rays;
    double mrays = render_seconds > 0 ? (double)rays / render_seconds * 1e-6 : 0;
    if (json) {
        printf("{\"input\": ");
        cli_json_string(stdout, input);
        printf(", \"output\": ");
        cli_json_string(stdout, output);
        printf(", \"width\": %ld, \"height\": %ld, \"frames\": %d, \"triangles\": %llu,"
               " \"load_seconds\": %.6f, \"render_seconds\": %.6f, \"seconds_per_frame\": %.6f,"
               " \"rays\": {\"primary\": %llu, \"supersample\": %llu, \"shadow\": %llu,"
               " \"reflection\": %llu, \"refraction\": %llu, \"total\": %llu},"
               " \"pixels_supersampled\": %llu, \"mrays_per_second\": %.3f}\n",
               width, height, nframes, (unsigned long long)si.triangle_count, t_load, render_seconds,
               render_seconds / nframes, (unsigned long long)total.primary_rays,
               (unsigned long long)total.supersample_rays, (unsigned long long)total.shadow_rays,
               (unsigned long long)total.reflection_rays, (unsigned long long)total.refraction_rays,
               (unsigned long long)rays, (unsigned long long)total.pixels_supersampled, mrays);
    } else if (stats) {
        printf("scene        %s (%llu triangles), loaded in %.3f s\n", input,
               (unsigned long long)si.triangle_count, t_load);
        printf("image        %ldx%ld, %d frame(s), %.4f s per frame (%.1f fps)\n", width, height, nframes,
               render_seconds / nframes, render_seconds > 0 ? nframes / render_seconds : 0.0);
        printf("rays         primary %llu, supersample %llu, shadow %llu, reflection %llu, refraction %llu\n",
               (unsigned long long)total.primary_rays, (unsigned long long)total.supersample_rays,
               (unsigned long long)total.shadow_rays, (unsigned long long)total.reflection_rays,
               (unsigned long long)total.refraction_rays);
        printf("throughput   %.2f Mrays/s (%llu rays)\n", mrays, (unsigned long long)rays);
    } else if (!quiet && frames == 0) {
        fprintf(stderr, "kdrender: wrote %s (%ldx%ld, %.3f s)\n", output, width, height, render_seconds);
    }
out:
    free(img);
    kdrt_camera_release(cam);
    kdrt_tree_release(tree);
    return code;
}
