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
#include "view_opts.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <errno.h>
#include <limits.h>
#include <unistd.h>

enum { EXIT_USAGE = 1, EXIT_INPUT = 2, EXIT_OUTPUT = 3, EXIT_OTHER = 5 };

static void usage(FILE *f, const view_opts *d)
{
    fprintf(f,
            "usage: kdrender INPUT(.obj|.obj.gz|.kdtree) -o OUTPUT(.png|.ppm|.pfm|.hdr) [options]\n"
            "\n"
            "Ray trace a scene (Phong shading, shadows, reflection, refraction) and write an image.\n"
            "\n"
            "image:\n"
            "  -o, --output FILE        .png / .ppm (8-bit sRGB), .pfm (linear float) or .hdr\n"
            "                           (Radiance RGBE, linear), by extension\n");
    view_opts_usage(f, VO_SIZE, d);
    fputs("camera (default: --view fit):\n", f);
    view_opts_usage(f, VO_CAMERA, d);
    fputs("  --frames N               render N frames orbiting 360/N degrees each around the\n"
          "                           look-at point, written as NAME_0001.EXT, NAME_0002.EXT, ...\n"
          "  --camera-path FILE       render one frame per line of FILE, 'EX,EY,EZ LX,LY,LZ [FOV]'\n"
          "                           (eye, look-at, vertical fov in degrees, --fov when left out;\n"
          "                           '#' starts a comment line), written as NAME_0001.EXT, ...\n"
          "                           (up as --up)\n"
          "lights (repeatable; added to the scene's own lights and its emissive triangles, which\n"
          "are area lights; with none of these a headlight above the eye is used):\n", f);
    view_opts_usage(f, VO_LIGHTS, d);
    fputs("materials (repeatable; NAME is a material name from the MTL file, or * for all):\n", f);
    view_opts_usage(f, VO_MATERIALS, d);
    fputs("rendering:\n", f);
    view_opts_usage(f, VO_AA | VO_SHADING | VO_SCHEDULE | VO_TILES, d);
    fputs("output:\n"
            "  --stats                  print time, rays per kind and Mrays/s\n"
            "  --json                   print the same as JSON on stdout\n"
            "  -q, --quiet              no progress bar, no summary\n"
            "  -h, --help, --version\n"
            "\n"
            "exit status: 0 ok, 1 usage error, 2 input error (missing or malformed scene),\n"
            "3 output error (image not writable), 5 other failure\n", f);
}

static int fail(int code, const char *what)
{
    fprintf(stderr, "kdrender: %s%s%s\n", what ? what : "", what ? ": " : "", kdrt_last_error());
    return code;
}

/* One frame of a --camera-path file; fov 0 keeps the camera's. */
typedef struct path_key {
    float eye[3], look[3], fov;
    int line;
} path_key;

/* Read a --camera-path file into *keys (malloc'd, *n of them). Returns 0, or an exit code after
 * printing FILE:LINE and what is wrong. */
static int read_camera_path(const char *file, path_key **keys, int *n)
{
    FILE *f = fopen(file, "r");
    if (!f) {
        fprintf(stderr, "kdrender: %s: %s\n", file, strerror(errno));
        return EXIT_INPUT;
    }
    char line[1024];
    int cap = 0, lineno = 0, code = 0;
    *keys = NULL;
    *n = 0;
    while (fgets(line, sizeof line, f)) {
        lineno++;
        if (!strchr(line, '\n') && !feof(f)) {
            fprintf(stderr, "kdrender: %s:%d: line longer than %d bytes\n", file, lineno, (int)sizeof line - 2);
            code = EXIT_INPUT;
            break;
        }
        char *tok[4], *save = NULL;
        int nt = 0;
        for (char *t = strtok_r(line, " \t\r\n", &save); t; t = strtok_r(NULL, " \t\r\n", &save)) {
            if (nt == 0 && t[0] == '#') break;
            if (nt == 4) {
                nt = 5;
                break;
            }
            tok[nt++] = t;
        }
        if (nt == 0) continue;
        path_key k = {{0, 0, 0}, {0, 0, 0}, 0.0f, lineno};
        if (nt < 2 || nt > 3 || !cli_parse_floats(tok[0], k.eye, 3) || !cli_parse_floats(tok[1], k.look, 3) ||
            (nt == 3 && !cli_parse_float(tok[2], 0.01f, 179.99f, &k.fov))) {
            fprintf(stderr, "kdrender: %s:%d: expected 'EX,EY,EZ LX,LY,LZ [FOV]' (FOV in [0.01, 179.99])\n",
                    file, lineno);
            code = EXIT_INPUT;
            break;
        }
        if (*n == 100000) {
            fprintf(stderr, "kdrender: %s:%d: more than 100000 frames\n", file, lineno);
            code = EXIT_INPUT;
            break;
        }
        if (*n == cap) {
            cap = cap ? 2 * cap : 64;
            path_key *p = realloc(*keys, (size_t)cap * sizeof *p);
            if (!p) {
                fprintf(stderr, "kdrender: out of memory reading %s\n", file);
                code = EXIT_OTHER;
                break;
            }
            *keys = p;
        }
        (*keys)[(*n)++] = k;
    }
    if (!code && ferror(f)) {
        fprintf(stderr, "kdrender: %s: read error\n", file);
        code = EXIT_INPUT;
    }
    if (!code && *n == 0) {
        fprintf(stderr, "kdrender: %s: no frames (one 'EX,EY,EZ LX,LY,LZ [FOV]' per line)\n", file);
        code = EXIT_INPUT;
    }
    fclose(f);
    if (code) {
        free(*keys);
        *keys = NULL;
        *n = 0;
    }
    return code;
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

static int on_progress(void *user, double fraction)
{
    cli_progress_update(user, fraction);
    return 0;
}

/* Render one frame, with a progress bar on a terminal (the library's progress callback: the
 * same one call, so the same rays and statistics as without a terminal). */
static kdrt_status render_frame(const kdrt_tree *tree, const kdrt_camera *cam, const kdrt_render_options *o,
                                float *img, cli_progress *bar, kdrt_render_stats *st)
{
    kdrt_render_options ro = *o;
    if (bar->enabled) {
        ro.progress = on_progress;
        ro.progress_user = bar;
    }
    kdrt_status s = kdrt_render(tree, cam, &ro, img, st);
    if (bar->enabled) cli_progress_done(bar);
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
    const unsigned groups = VO_SIZE | VO_CAMERA | VO_LIGHTS | VO_MATERIALS | VO_SHADING | VO_AA | VO_SCHEDULE |
                            VO_TILES;
    const char *input = NULL, *output = NULL;
    bool quiet = false, json = false, stats = false;
    long frames = 0;
    const char *path_file = NULL;
    path_key *keys = NULL;
    int nkeys = 0;
    float base_fov = 45.0f;   /* --camera-path lines without a FOV: the camera's (--fov) */
    view_opts vo;
    view_opts_init(&vo, "kdrender", 640, 480, 65536);
    kdrt_render_options opt;
    kdrt_render_options_init(&opt);
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = NULL;
        int r;
        if (!strcmp(a, "-h") || !strcmp(a, "--help")) {
            usage(stdout, &vo);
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
        } else if ((r = view_opts_parse(&vo, &opt, groups, argc, argv, &i, &v, stderr)) != 0) {
            if (r == -1) goto missing;
            if (r == -2) goto bad;
            if (r == -3) return EXIT_USAGE;
        } else if ((r = cli_option_value2(argc, argv, &i, "-o", "--output", &v)) != 0) {
            if (r < 0) goto missing;
            output = v;
        } else if ((r = cli_option_value(argc, argv, &i, "--frames", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 1, 100000, &frames)) goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--camera-path", &v)) != 0) {
            if (r < 0) goto missing;
            path_file = v;
        } else if (!cli_input_argument(stderr, "kdrender", a, &input)) {
            return EXIT_USAGE;
        }
        continue;
    missing:
        return cli_option_error(stderr, "kdrender", a, v, true);
    bad:
        return cli_option_error(stderr, "kdrender", a, v, false);
    }
    if (!input) {
        fprintf(stderr, "kdrender: no input scene\n");
        usage(stderr, &vo);
        return EXIT_USAGE;
    }
    if (!output) {
        fprintf(stderr, "kdrender: no output image (-o OUTPUT.png)\n");
        return EXIT_USAGE;
    }
    if (path_file && frames > 0) {
        fprintf(stderr, "kdrender: give either --frames or --camera-path\n");
        return EXIT_USAGE;
    }

    if (!cli_ends_with(output, ".png") && !cli_ends_with(output, ".ppm") && !cli_ends_with(output, ".pfm") &&
        !cli_ends_with(output, ".hdr")) {
        fprintf(stderr, "kdrender: output '%s' must end in .png, .ppm, .pfm or .hdr\n", output);
        return EXIT_USAGE;
    }
    if (view_opts_check(&vo, stderr)) return EXIT_USAGE;
    const long width = vo.width, height = vo.height;

    /* Load. */
    double t0 = cli_now();
    kdrt_tree *tree = NULL;
    kdrt_status s;
    if (cli_ends_with(input, ".kdtree")) {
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
    if ((code = view_opts_apply_scene(&vo, scene, stderr)) != 0) goto out;
    if ((code = view_opts_camera(&vo, scene, input, &cam, stderr)) != 0) goto out;
    if (path_file) {
        if ((code = read_camera_path(path_file, &keys, &nkeys)) != 0) goto out;
        frames = nkeys;
        /* every frame's camera is checked before the first image is written */
        float e[3], l[3], up[3];
        kdrt_camera_get_view(cam, e, l, up);
        kdrt_camera_get_lens(cam, &base_fov, NULL, NULL);
        for (int k = 0; k < nkeys; k++) {
            kdrt_camera *probe = NULL;
            if (kdrt_camera_create(keys[k].eye, keys[k].look, up, keys[k].fov > 0 ? keys[k].fov : base_fov,
                                   (uint32_t)width, (uint32_t)height, &probe) != KDRT_OK) {
                fprintf(stderr, "kdrender: %s:%d: %s\n", path_file, keys[k].line, kdrt_last_error());
                code = EXIT_INPUT;
                goto out;
            }
            kdrt_camera_release(probe);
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
        if (keys) {
            float e[3], l[3], up[3];
            kdrt_camera_get_view(cam, e, l, up);
            if (kdrt_camera_set_view(cam, keys[f].eye, keys[f].look, up) != KDRT_OK ||
                kdrt_camera_set_fov(cam, keys[f].fov > 0 ? keys[f].fov : base_fov) != KDRT_OK) {
                fprintf(stderr, "kdrender: %s:%d: %s\n", path_file, keys[f].line, kdrt_last_error());
                code = EXIT_INPUT;
                goto out;
            }
        } else if (f > 0 &&
                   kdrt_camera_orbit(cam, NULL, KDRT_DIRECTION_RIGHT, 360.0f / (float)nframes) != KDRT_OK) {
            code = fail(EXIT_OTHER, "camera path");
            goto out;
        }
        cli_progress bar;
        cli_progress_init(&bar, frames > 0 ? "frame" : "rendering", quiet || json);
        kdrt_render_stats st;
        s = render_frame(tree, cam, &opt, img, &bar, &st);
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
    free(keys);
    kdrt_camera_release(cam);
    kdrt_tree_release(tree);
    return code;
}
