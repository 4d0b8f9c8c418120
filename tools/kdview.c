/* kdview - interactive progressive ray tracing viewer (GLFW + OpenGL), after the original
 * design's visual mode (thesis sec. 2.3 and appendix D): the image appears at once from a coarse
 * grid and sharpens while the camera is still; any camera change restarts the render job, which
 * drops the stale frame's work. Each finished full-quality frame is saved as a numbered PNG.
 *
 * Threads: the main thread owns the window, the camera and the scene; the job's callback (on a
 * worker thread) only copies the reported image into `shared` under its mutex and wakes the
 * main loop with glfwPostEmptyEvent(), which GLFW allows from any thread.
 *
 * Public header only (plus tools/cli.h). */
#include "cli.h"
#include "kdrt.h"
#include "view_opts.h"

#include <GLFW/glfw3.h>

#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>

enum { EXIT_USAGE = 1, EXIT_INPUT = 2, EXIT_OUTPUT = 3, EXIT_OTHER = 5 };

#define MAX_LIGHTS 64   /* lights added with the l key */
#define TILT_DEG 5.0f
#define ORBIT_DEG 10.0f
#define ZOOM_FACTOR 1.15f

static void usage(FILE *f, const view_opts *d)
{
    fprintf(f,
            "usage: kdview INPUT(.obj|.obj.gz|.kdtree) [options]\n"
            "\n"
            "Interactive progressive ray tracing: a coarse interpolated image at once, refined\n"
            "16 -> 8 -> 4 -> 2 -> 1 while the camera is still.\n"
            "\n"
            "window and camera (default: --view fit):\n");
    view_opts_usage(f, VO_SIZE | VO_CAMERA, d);
    fputs("lights (repeatable; the scene's own lights are kept) and rendering, as kdrender:\n", f);
    view_opts_usage(f, VO_LIGHTS | VO_AA_BASIC | VO_SHADING, d);
    fputs("  --grid N                 first grid spacing, a power of two (default 32)\n"
          "  --interpolation bilinear|thesis   (default bilinear)\n"
          "frames:\n"
          "  --out-dir DIR            where finished frames are saved (default .)\n"
          "  --prefix NAME            file names NAME_0001.png, ... (default scene)\n"
          "  --no-save                do not save frames\n"
          "scripting (headless use, e.g. under xvfb-run):\n"
          "  --keys SEQ               press these keys one after another, then quit once the\n"
          "                           last frame has finished; '.' waits for the current frame\n"
          "                           to finish, ' ' is ignored, 'q' quits\n"
          "  --keys-file FILE         read the key sequence from FILE ('-' for stdin)\n"
          "  --key-delay MS           pause between scripted keys (default 50)\n"
          "  --print-camera           print the final camera on exit\n"
          "  -q, --quiet              no per-frame lines on stdout\n"
          "  -h, --help\n"
          "\n"
          "keys: w/s/a/d tilt, z/x zoom in/out, 8/5/4/6 or arrows orbit (mouse drag too),\n"
          "i adaptive supersampling on/off, o progressive on/off, p next surface preset,\n"
          "l add a random light, k remove the last added light, g random background,\n"
          "h help, q or Esc quit.\n"
          "\n"
          "exit status: 0 ok, 1 usage error, 2 input error, 3 output error, 5 other failure\n", f);
}

static const char *help_text =
    "kdview keys:\n"
    "  w/s/a/d   tilt the view up/down/left/right\n"
    "  z/x       zoom in/out\n"
    "  8/5/4/6   orbit up/down/left/right (also arrow keys, mouse drag)\n"
    "  i         adaptive supersampling on/off\n"
    "  o         progressive rendering on/off\n"
    "  p         next predefined surface\n"
    "  l / k     add a random light / remove the last added light\n"
    "  g         random background colour\n"
    "  h         this help;  q, Esc: quit\n";

/* ---- state shared with the job's callback ---- */

typedef struct shared {
    pthread_mutex_t mu;
    uint32_t w, h;
    float *display;          /* latest reported image */
    bool display_dirty;
    float *final_image;      /* latest full-quality image, to be saved */
    bool final_pending;
    kdrt_job_progress final_progress; /* the report of final_image (rgb not kept) */
    uint32_t frames_dropped; /* finals that arrived before the previous one was saved */
    kdrt_job_progress last;  /* rgb not valid outside the callback */
    uint32_t want_frame;     /* job frame number of the current camera/options */
    bool frame_done;         /* frame want_frame has delivered its final image */
    uint32_t frames_final;
} shared;

static int on_progress(void *user, const kdrt_job_progress *p)
{
    shared *sh = user;
    size_t n = (size_t)p->width * p->height * 3;
    pthread_mutex_lock(&sh->mu);
    if (p->width == sh->w && p->height == sh->h) {
        memcpy(sh->display, p->rgb, n * sizeof(float));
        sh->display_dirty = true;
        if (p->final) {
            if (sh->final_pending) sh->frames_dropped++;
            memcpy(sh->final_image, p->rgb, n * sizeof(float));
            sh->final_pending = true;
            sh->final_progress = *p;
            sh->final_progress.rgb = NULL;
            if (p->frame == sh->want_frame) sh->frame_done = true;
            sh->frames_final++;
        }
        sh->last = *p;
        sh->last.rgb = NULL;
    }
    pthread_mutex_unlock(&sh->mu);
    glfwPostEmptyEvent();
    return 0;
}

/* ---- the viewer ---- */

typedef struct material_preset {
    const char *name;
    float diffuse[3], specular[3];
    float shininess, reflectivity, transparency, ior;
    int32_t illum;
} material_preset;

/* Predefined surfaces applied to every material ('p'); index 0 restores the scene's own. */
static const material_preset presets[] = {
    {"scene materials", {0}, {0}, 0, 0, 0, 0, 0},
    {"matte clay", {0.75f, 0.55f, 0.45f}, {0, 0, 0}, 1, 0, 0, 1, 1},
    {"shiny plastic", {0.2f, 0.35f, 0.8f}, {0.6f, 0.6f, 0.6f}, 80, 0, 0, 1, 2},
    {"chrome", {0.1f, 0.1f, 0.1f}, {0.9f, 0.9f, 0.9f}, 200, 0.85f, 0, 1, 3},
    {"gold", {0.35f, 0.25f, 0.05f}, {1.0f, 0.8f, 0.3f}, 120, 0.6f, 0, 1, 3},
    {"glass", {0.05f, 0.05f, 0.05f}, {0.8f, 0.8f, 0.8f}, 150, 0.1f, 0.9f, 1.5f, 7},
};
#define PRESET_COUNT (sizeof presets / sizeof presets[0])

typedef struct viewer {
    kdrt_tree *tree;
    kdrt_scene *scene;
    kdrt_camera *camera;
    kdrt_job *job;
    kdrt_job_options opt;
    shared sh;
    GLFWwindow *window;
    GLuint texture;
    unsigned char *pixels;   /* 8-bit sRGB for the texture */
    unsigned char srgb[4096];

    uint32_t material_count;
    kdrt_material *original_materials;
    kdrt_material original_default;   /* the default material (triangles without one) */
    size_t preset;
    uint32_t base_lights, added_lights;
    float scene_min[3], scene_max[3];
    uint64_t rng;

    bool save;
    const char *out_dir, *prefix;
    uint32_t saved;
    bool quiet;
    bool drag;
    double drag_x, drag_y;
    double frame_start;
    int exit_code;
} viewer;

static double uniform(viewer *v)
{
    v->rng = v->rng * 6364136223846793005ull + 1442695040888963407ull;
    return (double)(v->rng >> 11) * (1.0 / 9007199254740992.0);
}

static void srgb_table(unsigned char *t)
{
    for (int i = 0; i < 4096; i++) {
        double x = (i + 0.5) / 4096.0;
        double y = x <= 0.0031308 ? 12.92 * x : 1.055 * pow(x, 1.0 / 2.4) - 0.055;
        t[i] = (unsigned char)lrint(y * 255.0);
    }
}

static void restart(viewer *v)
{
    /* The job numbers its frames 1, 2, ... per restart; a late final report of the previous
     * frame is still saved but does not count as this frame's. */
    pthread_mutex_lock(&v->sh.mu);
    v->sh.frame_done = false;
    v->sh.want_frame++;
    pthread_mutex_unlock(&v->sh.mu);
    v->frame_start = cli_now();
    if (kdrt_job_restart(v->job, v->camera, &v->opt) != KDRT_OK) {
        fprintf(stderr, "kdview: restart: %s\n", kdrt_last_error());
        v->exit_code = EXIT_OTHER;
        glfwSetWindowShouldClose(v->window, 1);
    }
}

/* Scene edits are allowed only while no frame reads the scene. */
static void pause_job(viewer *v)
{
    kdrt_job_cancel(v->job);
    (void)kdrt_job_wait(v->job);
}

/* The preset's surface on one material (index 0: the material as it was). */
static kdrt_material preset_material(const material_preset *p, size_t preset, kdrt_material mat)
{
    if (preset != 0) {
        memcpy(mat.diffuse, p->diffuse, sizeof mat.diffuse);
        memcpy(mat.specular, p->specular, sizeof mat.specular);
        memset(mat.ambient, 0, sizeof mat.ambient);
        mat.shininess = p->shininess;
        mat.reflectivity = p->reflectivity;
        mat.transparency = p->transparency;
        mat.ior = p->ior;
        mat.illum = p->illum;
        /* emission kept: emissive panels stay lights */
    }
    return mat;
}

static void apply_preset(viewer *v)
{
    pause_job(v);
    const material_preset *p = &presets[v->preset];
    for (uint32_t m = 0; m < v->material_count; m++) {
        kdrt_material mat = preset_material(p, v->preset, v->original_materials[m]);
        kdrt_scene_set_material(v->scene, m, &mat);
    }
    /* and the triangles without a material (all of them in a scene without materials) */
    kdrt_material def = preset_material(p, v->preset, v->original_default);
    kdrt_scene_set_default_material(v->scene, &def);
    if (!v->quiet) printf("surface: %s\n", p->name);
    restart(v);
}

static void add_random_light(viewer *v)
{
    if (v->added_lights >= MAX_LIGHTS) return;
    pause_job(v);
    kdrt_light l;
    kdrt_light_init(&l);
    for (int i = 0; i < 3; i++) {
        float ext = v->scene_max[i] - v->scene_min[i];
        l.position[i] = v->scene_min[i] + (float)(uniform(v) * 1.6 - 0.3) * ext;
        l.color[i] = (float)(0.3 + 0.7 * uniform(v));
    }
    l.position[1] = v->scene_max[1] + 0.3f * (v->scene_max[1] - v->scene_min[1]);
    if (kdrt_scene_add_light(v->scene, &l, NULL) == KDRT_OK) {
        v->added_lights++;
        if (!v->quiet)
            printf("light %u at %.3g,%.3g,%.3g colour %.2f,%.2f,%.2f\n", v->added_lights, l.position[0],
                   l.position[1], l.position[2], l.color[0], l.color[1], l.color[2]);
    }
    restart(v);
}

static void remove_light(viewer *v)
{
    if (v->added_lights == 0) return;
    pause_job(v);
    kdrt_scene_remove_light(v->scene, v->base_lights + v->added_lights - 1);
    v->added_lights--;
    if (!v->quiet) printf("removed light, %u added lights left\n", v->added_lights);
    restart(v);
}

static void camera_op(viewer *v, char op)
{
    kdrt_status s = KDRT_OK;
    switch (op) {
    case 'w': s = kdrt_camera_tilt(v->camera, KDRT_DIRECTION_UP, TILT_DEG); break;
    case 's': s = kdrt_camera_tilt(v->camera, KDRT_DIRECTION_DOWN, TILT_DEG); break;
    case 'a': s = kdrt_camera_tilt(v->camera, KDRT_DIRECTION_LEFT, TILT_DEG); break;
    case 'd': s = kdrt_camera_tilt(v->camera, KDRT_DIRECTION_RIGHT, TILT_DEG); break;
    case 'z': s = kdrt_camera_zoom(v->camera, ZOOM_FACTOR); break;
    case 'x': s = kdrt_camera_zoom(v->camera, 1.0f / ZOOM_FACTOR); break;
    case '8': s = kdrt_camera_orbit(v->camera, NULL, KDRT_DIRECTION_UP, ORBIT_DEG); break;
    case '5': s = kdrt_camera_orbit(v->camera, NULL, KDRT_DIRECTION_DOWN, ORBIT_DEG); break;
    case '4': s = kdrt_camera_orbit(v->camera, NULL, KDRT_DIRECTION_LEFT, ORBIT_DEG); break;
    case '6': s = kdrt_camera_orbit(v->camera, NULL, KDRT_DIRECTION_RIGHT, ORBIT_DEG); break;
    default: return;
    }
    if (s == KDRT_OK) restart(v);   /* an invalid move (degenerate view) is ignored */
}

/* One key of the original program's set (or of a script). Returns false for quit. */
static bool key(viewer *v, char c)
{
    switch (c) {
    case 'w': case 's': case 'a': case 'd': case 'z': case 'x':
    case '8': case '5': case '4': case '6':
        camera_op(v, c);
        break;
    case 'i':
        v->opt.render.aa_mode = v->opt.render.aa_mode == KDRT_AA_ADAPTIVE ? KDRT_AA_OFF : KDRT_AA_ADAPTIVE;
        if (!v->quiet) printf("adaptive supersampling %s\n", v->opt.render.aa_mode ? "on" : "off");
        restart(v);
        break;
    case 'o':
        v->opt.grid_spacing = v->opt.grid_spacing > 1 ? 1 : 32;
        if (!v->quiet) printf("progressive %s\n", v->opt.grid_spacing > 1 ? "on" : "off");
        restart(v);
        break;
    case 'p':
        v->preset = (v->preset + 1) % PRESET_COUNT;
        apply_preset(v);
        break;
    case 'l': add_random_light(v); break;
    case 'k': remove_light(v); break;
    case 'g':
        for (int i = 0; i < 3; i++) v->opt.render.background[i] = (float)uniform(v);
        restart(v);
        break;
    case 'h': fputs(help_text, stdout); fflush(stdout); break;
    case 'q': return false;
    default: break;
    }
    return true;
}

static void on_key(GLFWwindow *w, int k, int scancode, int action, int mods)
{
    (void)scancode;
    (void)mods;
    viewer *v = glfwGetWindowUserPointer(w);
    if (action != GLFW_PRESS && action != GLFW_REPEAT) return;
    char c = 0;
    switch (k) {
    case GLFW_KEY_ESCAPE: c = 'q'; break;
    case GLFW_KEY_UP: c = '8'; break;
    case GLFW_KEY_DOWN: c = '5'; break;
    case GLFW_KEY_LEFT: c = '4'; break;
    case GLFW_KEY_RIGHT: c = '6'; break;
    case GLFW_KEY_KP_8: c = '8'; break;
    case GLFW_KEY_KP_5: c = '5'; break;
    case GLFW_KEY_KP_4: c = '4'; break;
    case GLFW_KEY_KP_6: c = '6'; break;
    default:
        if (k >= GLFW_KEY_A && k <= GLFW_KEY_Z) c = (char)('a' + (k - GLFW_KEY_A));
        else if (k >= GLFW_KEY_0 && k <= GLFW_KEY_9) c = (char)('0' + (k - GLFW_KEY_0));
        break;
    }
    if (c && !key(v, c)) glfwSetWindowShouldClose(w, 1);
}

static void on_button(GLFWwindow *w, int button, int action, int mods)
{
    (void)mods;
    viewer *v = glfwGetWindowUserPointer(w);
    if (button != GLFW_MOUSE_BUTTON_LEFT) return;
    v->drag = action == GLFW_PRESS;
    glfwGetCursorPos(w, &v->drag_x, &v->drag_y);
}

static void on_cursor(GLFWwindow *w, double x, double y)
{
    viewer *v = glfwGetWindowUserPointer(w);
    if (!v->drag) return;
    double dx = x - v->drag_x, dy = y - v->drag_y;
    if (fabs(dx) < 2 && fabs(dy) < 2) return;
    v->drag_x = x;
    v->drag_y = y;
    /* dragging moves the scene with the pointer: the camera orbits the other way */
    bool ok = true;
    if (dx != 0)
        ok = kdrt_camera_orbit(v->camera, NULL, dx > 0 ? KDRT_DIRECTION_LEFT : KDRT_DIRECTION_RIGHT,
                               (float)fabs(dx) * 0.4f) == KDRT_OK && ok;
    if (dy != 0)
        ok = kdrt_camera_orbit(v->camera, NULL, dy > 0 ? KDRT_DIRECTION_UP : KDRT_DIRECTION_DOWN,
                               (float)fabs(dy) * 0.4f) == KDRT_OK && ok;
    (void)ok;
    restart(v);
}

static void draw(viewer *v)
{
    int fw, fh;
    glfwGetFramebufferSize(v->window, &fw, &fh);
    glViewport(0, 0, fw, fh);
    glClearColor(0, 0, 0, 1);
    glClear(GL_COLOR_BUFFER_BIT);
    glEnable(GL_TEXTURE_2D);
    glBindTexture(GL_TEXTURE_2D, v->texture);
    glMatrixMode(GL_PROJECTION);
    glLoadIdentity();
    glMatrixMode(GL_MODELVIEW);
    glLoadIdentity();
    /* The image's first row is its top: texture t = 0 at the top of the window. */
    glBegin(GL_QUADS);
    glTexCoord2f(0, 1); glVertex2f(-1, -1);
    glTexCoord2f(1, 1); glVertex2f(1, -1);
    glTexCoord2f(1, 0); glVertex2f(1, 1);
    glTexCoord2f(0, 0); glVertex2f(-1, 1);
    glEnd();
    glDisable(GL_TEXTURE_2D);
    glfwSwapBuffers(v->window);
}

static void upload(viewer *v)
{
    size_t n = (size_t)v->sh.w * v->sh.h * 3;
    for (size_t i = 0; i < n; i++) {
        float x = v->sh.display[i];
        int k = x > 0.0f ? (x < 1.0f ? (int)(x * 4096.0f) : 4095) : 0;   /* NaN -> 0 */
        v->pixels[i] = v->srgb[k];
    }
    glBindTexture(GL_TEXTURE_2D, v->texture);
    glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
    glTexSubImage2D(GL_TEXTURE_2D, 0, 0, 0, (GLsizei)v->sh.w, (GLsizei)v->sh.h, GL_RGB,
                    GL_UNSIGNED_BYTE, v->pixels);
}

static void update_title(viewer *v, const kdrt_job_progress *p, bool done)
{
    char title[256];
    double mrays = p->seconds > 0 ? (double)p->rays / p->seconds * 1e-6 : 0.0;
    snprintf(title, sizeof title,
             "kdview - level %u (grid %u)%s | %.1f ms | %.2f Mrays/s | AA %s | progressive %s | h: help",
             p->level, p->spacing, done ? " done" : "", p->seconds * 1e3, mrays,
             v->opt.render.aa_mode == KDRT_AA_ADAPTIVE ? "on" : "off", v->opt.grid_spacing > 1 ? "on" : "off");
    glfwSetWindowTitle(v->window, title);
}

static int save_frame(viewer *v, const float *img)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/%s_%04u.png", v->out_dir, v->prefix, v->saved + 1);
    if (kdrt_image_write(path, img, v->sh.w, v->sh.h, KDRT_IMAGE_PNG) != KDRT_OK) {
        fprintf(stderr, "kdview: %s\n", kdrt_last_error());
        return EXIT_OUTPUT;
    }
    v->saved++;
    if (!v->quiet) {
        printf("saved %s\n", path);
        fflush(stdout);
    }
    return 0;
}

static char *read_keys_file(const char *path)
{
    FILE *f = strcmp(path, "-") ? fopen(path, "r") : stdin;
    if (!f) return NULL;
    size_t cap = 256, n = 0;
    char *s = malloc(cap);
    int c;
    while (s && (c = fgetc(f)) != EOF) {
        if (n + 1 >= cap) {
            char *t = realloc(s, cap *= 2);
            if (!t) { free(s); s = NULL; break; }
            s = t;
        }
        if (c != '\n' && c != '\r' && c != '\t') s[n++] = (char)c;
    }
    if (s) s[n] = '\0';
    if (f != stdin) fclose(f);
    return s;
}

int main(int argc, char **argv)
{
    const unsigned groups = VO_SIZE | VO_CAMERA | VO_LIGHTS | VO_SHADING | VO_AA_BASIC;
    const char *input = NULL, *keys = NULL, *keys_file = NULL;
    long key_delay_ms = 50;
    bool print_camera = false;
    view_opts vo;
    view_opts_init(&vo, "kdview", 512, 512, 16384);
    viewer v;
    memset(&v, 0, sizeof v);
    v.save = true;
    v.out_dir = ".";
    v.prefix = "scene";
    v.rng = 0x2545f4914f6cdd1dull;
    kdrt_job_options_init(&v.opt);

    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *val = NULL;
        int r;
        long n;
        if (!strcmp(a, "-h") || !strcmp(a, "--help")) {
            usage(stdout, &vo);
            return 0;
        } else if (!strcmp(a, "-q") || !strcmp(a, "--quiet")) {
            v.quiet = true;
        } else if (!strcmp(a, "--no-save")) {
            v.save = false;
        } else if (!strcmp(a, "--print-camera")) {
            print_camera = true;
        } else if ((r = view_opts_parse(&vo, &v.opt.render, groups, argc, argv, &i, &val, stderr)) != 0) {
            if (r == -1) goto missing;
            if (r == -2) goto bad;
            if (r == -3) return EXIT_USAGE;
        } else if ((r = cli_option_value(argc, argv, &i, "--grid", &val)) != 0) {
            if (r < 0 || !cli_parse_long(val, 1, 1024, &n) || (n & (n - 1))) goto bad;
            v.opt.grid_spacing = (uint32_t)n;
        } else if ((r = cli_option_value(argc, argv, &i, "--interpolation", &val)) != 0) {
            if (r < 0) goto missing;
            if (!strcmp(val, "bilinear")) v.opt.interpolation = KDRT_INTERP_BILINEAR;
            else if (!strcmp(val, "thesis")) v.opt.interpolation = KDRT_INTERP_THESIS;
            else goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--out-dir", &val)) != 0) {
            if (r < 0) goto missing;
            v.out_dir = val;
        } else if ((r = cli_option_value(argc, argv, &i, "--prefix", &val)) != 0) {
            if (r < 0) goto missing;
            v.prefix = val;
        } else if ((r = cli_option_value(argc, argv, &i, "--keys", &val)) != 0) {
            if (r < 0) goto missing;
            keys = val;
        } else if ((r = cli_option_value(argc, argv, &i, "--keys-file", &val)) != 0) {
            if (r < 0) goto missing;
            keys_file = val;
        } else if ((r = cli_option_value(argc, argv, &i, "--key-delay", &val)) != 0) {
            if (r < 0 || !cli_parse_long(val, 0, 60000, &key_delay_ms)) goto bad;
        } else if (!cli_input_argument(stderr, "kdview", a, &input)) {
            return EXIT_USAGE;
        }
        continue;
    missing:
        return cli_option_error(stderr, "kdview", a, val, true);
    bad:
        return cli_option_error(stderr, "kdview", a, val, false);
    }
    if (!input) {
        fprintf(stderr, "kdview: no input scene\n");
        usage(stderr, &vo);
        return EXIT_USAGE;
    }
    if (view_opts_check(&vo, stderr)) return EXIT_USAGE;
    const long width = vo.width, height = vo.height;
    char *script = NULL;
    if (keys_file) {
        script = read_keys_file(keys_file);
        if (!script) {
            fprintf(stderr, "kdview: cannot read keys from '%s': %s\n", keys_file, strerror(errno));
            return EXIT_INPUT;
        }
        keys = script;
    }
    if (v.save) {
        struct stat st;
        if (stat(v.out_dir, &st) != 0 && mkdir(v.out_dir, 0777) != 0) {
            fprintf(stderr, "kdview: cannot create '%s': %s\n", v.out_dir, strerror(errno));
            free(script);
            return EXIT_OUTPUT;
        }
    }

    /* Scene. */
    kdrt_status s;
    if (cli_ends_with(input, ".kdtree")) {
        s = kdrt_tree_load(input, &v.tree);
    } else {
        kdrt_scene *scene = NULL;
        s = kdrt_scene_load(input, NULL, &scene);
        if (s == KDRT_OK) {
            s = kdrt_tree_build(scene, NULL, &v.tree);
            kdrt_scene_release(scene);
        }
    }
    if (s != KDRT_OK) {
        fprintf(stderr, "kdview: %s: %s\n", input, kdrt_last_error());
        free(script);
        return s == KDRT_ERR_OUT_OF_MEMORY ? EXIT_OTHER : EXIT_INPUT;
    }
    v.scene = kdrt_tree_scene(v.tree);
    kdrt_scene_info si;
    kdrt_scene_get_info(v.scene, &si);
    memcpy(v.scene_min, si.bounds_min, sizeof v.scene_min);
    memcpy(v.scene_max, si.bounds_max, sizeof v.scene_max);
    if (view_opts_apply_scene(&vo, v.scene, stderr)) {
        kdrt_tree_release(v.tree);
        free(script);
        return EXIT_USAGE;
    }
    kdrt_scene_get_info(v.scene, &si);
    v.base_lights = si.light_count;
    v.material_count = si.material_count;
    v.original_materials = calloc(v.material_count ? v.material_count : 1, sizeof *v.original_materials);
    for (uint32_t m = 0; m < v.material_count; m++) kdrt_scene_get_material(v.scene, m, &v.original_materials[m]);
    kdrt_scene_get_default_material(v.scene, &v.original_default);

    /* The start camera, as kdrender's. */
    int code = view_opts_camera(&vo, v.scene, input, &v.camera, stderr);
    if (code) {
        kdrt_tree_release(v.tree);
        free(script);
        return code;
    }

    /* Window. */
    if (!glfwInit()) {
        fprintf(stderr, "kdview: cannot initialise GLFW (no display?)\n");
        kdrt_camera_release(v.camera);
        kdrt_tree_release(v.tree);
        free(script);
        return EXIT_OTHER;
    }
    glfwWindowHint(GLFW_RESIZABLE, GLFW_TRUE);
    v.window = glfwCreateWindow((int)width, (int)height, "kdview", NULL, NULL);
    if (!v.window) {
        fprintf(stderr, "kdview: cannot open a %ldx%ld OpenGL window\n", width, height);
        glfwTerminate();
        kdrt_camera_release(v.camera);
        kdrt_tree_release(v.tree);
        free(script);
        return EXIT_OTHER;
    }
    glfwMakeContextCurrent(v.window);
    glfwSwapInterval(0);
    glfwSetWindowUserPointer(v.window, &v);
    glfwSetKeyCallback(v.window, on_key);
    glfwSetMouseButtonCallback(v.window, on_button);
    glfwSetCursorPosCallback(v.window, on_cursor);
    glGenTextures(1, &v.texture);
    glBindTexture(GL_TEXTURE_2D, v.texture);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_LINEAR);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
    glTexImage2D(GL_TEXTURE_2D, 0, GL_RGB8, (GLsizei)width, (GLsizei)height, 0, GL_RGB, GL_UNSIGNED_BYTE, NULL);
    srgb_table(v.srgb);

    size_t npix = (size_t)width * (size_t)height;
    pthread_mutex_init(&v.sh.mu, NULL);
    v.sh.w = (uint32_t)width;
    v.sh.h = (uint32_t)height;
    v.sh.want_frame = 1;
    v.sh.display = calloc(npix * 3, sizeof(float));
    v.sh.final_image = calloc(npix * 3, sizeof(float));
    v.pixels = calloc(npix * 3, 1);
    float *save_buf = calloc(npix * 3, sizeof(float));
    if (!v.sh.display || !v.sh.final_image || !v.pixels || !save_buf || !v.original_materials) {
        fprintf(stderr, "kdview: out of memory\n");
        return EXIT_OTHER;
    }
    v.frame_start = cli_now();
    if (kdrt_job_start(v.tree, v.camera, &v.opt, on_progress, &v.sh, &v.job) != KDRT_OK) {
        fprintf(stderr, "kdview: %s\n", kdrt_last_error());
        return EXIT_OTHER;
    }
    if (!v.quiet) printf("kdview: %s, %llu triangles, %ldx%ld; press h for help\n", input,
                         (unsigned long long)si.triangle_count, width, height);

    /* Main loop: scripted keys, display updates, saving. */
    size_t script_pos = 0;
    double next_key = cli_now() + key_delay_ms * 1e-3;
    bool script_done = keys == NULL;
    while (!glfwWindowShouldClose(v.window)) {
        glfwWaitEventsTimeout(0.005);
        kdrt_job_progress last, fin;
        bool dirty, final_pending, frame_done;
        pthread_mutex_lock(&v.sh.mu);
        dirty = v.sh.display_dirty;
        v.sh.display_dirty = false;
        final_pending = v.sh.final_pending;
        if (final_pending) memcpy(save_buf, v.sh.final_image, npix * 3 * sizeof(float));
        v.sh.final_pending = false;
        frame_done = v.sh.frame_done;
        last = v.sh.last;
        fin = v.sh.final_progress;
        if (dirty) upload(&v);
        pthread_mutex_unlock(&v.sh.mu);
        if (dirty) {
            draw(&v);
            update_title(&v, &last, frame_done);
        }
        if (final_pending) {
            if (!v.quiet) {
                printf("frame %u: %.1f ms, %.2f Mrays/s\n", fin.frame, fin.seconds * 1e3,
                       fin.seconds > 0 ? (double)fin.rays / fin.seconds * 1e-6 : 0.0);
                fflush(stdout);
            }
            if (v.save) {
                int r = save_frame(&v, save_buf);
                if (r) {
                    v.exit_code = r;
                    break;
                }
            }
        }
        if (!script_done && cli_now() >= next_key) {
            char c = keys[script_pos];
            if (c == '\0') {
                /* end of the script: quit once the current frame is finished and saved */
                if (frame_done && !final_pending) break;
            } else if (c == '.') {
                if (frame_done && !final_pending) script_pos++;
            } else {
                script_pos++;
                next_key = cli_now() + key_delay_ms * 1e-3;
                if (!key(&v, c)) break;
            }
        }
    }

    kdrt_job_destroy(v.job);
    if (print_camera) {
        float e[3], l[3], u[3];
        kdrt_camera_get_view(v.camera, e, l, u);
        printf("camera eye %.6g,%.6g,%.6g look-at %.6g,%.6g,%.6g up %.6g,%.6g,%.6g\n", e[0], e[1], e[2],
               l[0], l[1], l[2], u[0], u[1], u[2]);
    }
    if (!v.quiet)
        printf("frames saved: %u, finished: %u, not saved (a newer one came first): %u\n", v.saved,
               v.sh.frames_final, v.sh.frames_dropped);
    glDeleteTextures(1, &v.texture);
    glfwDestroyWindow(v.window);
    glfwTerminate();
    pthread_mutex_destroy(&v.sh.mu);
    free(v.sh.display);
    free(v.sh.final_image);
    free(v.pixels);
    free(save_buf);
    free(v.original_materials);
    free(script);
    kdrt_camera_release(v.camera);
    kdrt_tree_release(v.tree);
    return v.exit_code;
}
