/* kdrender-mpi - kdrender's renderer distributed over MPI ranks (run under mpirun).
 *
 *   mpirun -np N kdrender-mpi scene.kdtree --frames 100 -o out/frame.png   frame sequence
 *   mpirun -np N kdrender-mpi scene.kdtree --size 16384x16384 -o poster.pfm  one large image
 *
 * The camera, its orbit path and the file names follow kdrender exactly (frame k is the start
 * camera orbited k times by 360/N degrees to the right, written as NAME_0001.EXT ...), so a frame
 * or an image is bit-identical to kdrender's with the same options. Every rank memory-maps the
 * .kdtree itself; see kdrt_mpi.h for the protocol and the failure model.
 *
 * Exit codes: 0 success, 1 usage, 2 input (missing/malformed .kdtree, ranks disagree), 3 output,
 * 4 unfinished (a frame failed or the job was interrupted; rerun to complete), 5 other. */
#include "../cli.h"
#include "kdrt.h"
#include "kdrt_mpi.h"

#include <mpi.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

enum { EXIT_USAGE = 1, EXIT_INPUT = 2, EXIT_OUTPUT = 3, EXIT_UNFINISHED = 4, EXIT_OTHER = 5 };

static int g_rank;

static void usage(FILE *f)
{
    fprintf(f,
            "usage: mpirun -np N kdrender-mpi INPUT.kdtree -o OUTPUT(.png|.ppm|.pfm) [options]\n"
            "\n"
            "Render a frame sequence (--frames N) or one large image over MPI ranks. Rank 0 hands\n"
            "out frames or tiles on request and renders too; each rank uses --threads threads.\n"
            "\n"
            "kdrender options (same meaning and defaults):\n"
            "  -o, --output FILE  --size WxH  --eye X,Y,Z --look-at X,Y,Z --up X,Y,Z  --fov DEG\n"
            "  --view fit  --orbit YAW,PITCH  --frames N (NAME_0001.EXT ...)\n"
            "  --aa off|adaptive|jitter|N  --aa-threshold X  --aa-depth N  --max-depth N\n"
            "  --no-shadows  --ambient R,G,B  --background R,G,B  --area-samples N  --seed N\n"
            "  --tile N (the renderer's tile)  --threads N (per rank, 0 = all cores)  -q, --quiet\n"
            "distribution:\n"
            "  --mpi-tile N       edge of a distributed tile of a single image (default 128)\n"
            "  --prepass F        cost pre-pass at 1/F resolution orders the tiles, most expensive\n"
            "                     first (default 8; 0: row-major order, no pre-pass)\n"
            "  --prefetch K       items a worker holds at once (default: 1 for frames, 2 for tiles)\n"
            "  --journal FILE     frame journal on rank 0 (default OUTPUT.journal)\n"
            "  --force            re-render frames that are already on disk\n"
            "  --json             print a summary (times, bytes, messages) as JSON on stdout\n"
            "  --mpi              accepted and ignored (kdrender --mpi passes it on)\n"
            "\n"
            "Frames are written by the rank that rendered them (atomically); a rerun skips frames on\n"
            "disk. The output folder must be shared by all ranks.\n"
            "exit status: 0 ok, 1 usage, 2 input (or the ranks' scenes differ), 3 output,\n"
            "4 unfinished (failed or interrupted: rerun to complete), 5 other\n");
}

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

static bool ends_with(const char *s, const char *suffix)
{
    size_t a = strlen(s), b = strlen(suffix);
    return a >= b && !strcasecmp(s + a - b, suffix);
}

/* Print on rank 0 only and leave MPI; all ranks reach this with the same code. */
static int finish(int code)
{
    MPI_Finalize();
    return code;
}

#define SAY(...) do { if (g_rank == 0) fprintf(stderr, __VA_ARGS__); } while (0)

int main(int argc, char **argv)
{
    int provided = 0;
    if (MPI_Init_thread(&argc, &argv, MPI_THREAD_FUNNELED, &provided) != MPI_SUCCESS) {
        fprintf(stderr, "kdrender-mpi: MPI_Init_thread failed\n");
        return EXIT_OTHER;
    }
    int size;
    MPI_Comm_rank(MPI_COMM_WORLD, &g_rank);
    MPI_Comm_size(MPI_COMM_WORLD, &size);
    if (provided < MPI_THREAD_FUNNELED) {
        SAY("kdrender-mpi: the MPI library does not support MPI_THREAD_FUNNELED\n");
        return finish(EXIT_OTHER);
    }

    const char *input = NULL, *output = NULL, *journal = NULL;
    bool quiet = false, json = false, have_eye = false, have_look = false, fit = false, force = false;
    bool have_orbit = false;
    float eye[3] = {0, 0, 0}, look[3] = {0, 0, 0}, up[3] = {0, 1, 0}, fov = 45, orbit[2] = {0, 0};
    long width = 640, height = 480, frames = 0, mpi_tile = 128, prepass = 8, prefetch = 0;
    kdrt_render_options opt;
    kdrt_render_options_init(&opt);
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = NULL;
        int r;
        long n;
        if (!strcmp(a, "-h") || !strcmp(a, "--help")) {
            if (g_rank == 0) usage(stdout);
            return finish(0);
        } else if (!strcmp(a, "--version")) {
            if (g_rank == 0) printf("kdrender-mpi (libkdrt) %s\n", kdrt_version_string());
            return finish(0);
        } else if (!strcmp(a, "--mpi")) {
        } else if (!strcmp(a, "-q") || !strcmp(a, "--quiet")) {
            quiet = true;
        } else if (!strcmp(a, "--json")) {
            json = true;
        } else if (!strcmp(a, "--force")) {
            force = true;
        } else if (!strcmp(a, "--no-shadows")) {
            opt.shadows = 0;
        } else if (!strcmp(a, "-o") || (r = cli_option_value(argc, argv, &i, "--output", &v)) != 0) {
            if (!strcmp(a, "-o")) {
                if (i + 1 >= argc) goto missing;
                v = argv[++i];
            } else if (r < 0) goto missing;
            output = v;
        } else if ((r = cli_option_value(argc, argv, &i, "--journal", &v)) != 0) {
            if (r < 0) goto missing;
            journal = v;
        } else if ((r = cli_option_value(argc, argv, &i, "--size", &v)) != 0) {
            if (r < 0) goto missing;
            const char *x = strchr(v, 'x');
            char wbuf[32];
            if (!x || (size_t)(x - v) >= sizeof wbuf) goto bad;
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
        } else if ((r = cli_option_value(argc, argv, &i, "--tile", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 1, 1024, &n)) goto bad;
            opt.tile_size = (uint32_t)n;
        } else if ((r = cli_option_value(argc, argv, &i, "--seed", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 0, 0x7fffffffL, &n)) goto bad;
            opt.seed = (uint64_t)n;
        } else if ((r = cli_option_value(argc, argv, &i, "--mpi-tile", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 1, 4096, &mpi_tile)) goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--prepass", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 0, 256, &prepass)) goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--prefetch", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 1, 64, &prefetch)) goto bad;
        } else if (a[0] == '-' && a[1] != '\0') {
            SAY("kdrender-mpi: unknown or unsupported option '%s' (see kdrender-mpi --help;"
                " --light and --material are not supported yet)\n", a);
            return finish(EXIT_USAGE);
        } else if (!input) {
            input = a;
        } else {
            SAY("kdrender-mpi: more than one input ('%s' and '%s')\n", input, a);
            return finish(EXIT_USAGE);
        }
        continue;
    missing:
        SAY("kdrender-mpi: option '%s' needs a value\n", a);
        return finish(EXIT_USAGE);
    bad:
        SAY("kdrender-mpi: bad value '%s' for %s (see kdrender-mpi --help)\n", v, a);
        return finish(EXIT_USAGE);
    }
    if (!input || !output) {
        SAY("kdrender-mpi: %s\n", !input ? "no input .kdtree" : "no output image (-o OUTPUT.png)");
        return finish(EXIT_USAGE);
    }
    if (!ends_with(input, ".kdtree")) {
        SAY("kdrender-mpi: '%s': the input must be a .kdtree file (make one with kdbuild), which"
            " every rank memory-maps\n", input);
        return finish(EXIT_USAGE);
    }
    if (!ends_with(output, ".png") && !ends_with(output, ".ppm") && !ends_with(output, ".pfm")) {
        SAY("kdrender-mpi: output '%s' must end in .png, .ppm or .pfm\n", output);
        return finish(EXIT_USAGE);
    }
    if (have_eye != have_look && !fit) {
        SAY("kdrender-mpi: give both --eye and --look-at, or --view fit\n");
        return finish(EXIT_USAGE);
    }

    /* Every rank maps the file; a failure anywhere stops everyone with the same code. */
    double t0 = cli_now();
    kdrt_tree *tree = NULL;
    kdrt_status s = kdrt_tree_load(input, &tree);
    char err[1024] = "";
    if (s != KDRT_OK) snprintf(err, sizeof err, "%s", kdrt_last_error());
    int bad_rank = s != KDRT_OK ? g_rank : -1, first_bad = -1;
    MPI_Allreduce(&bad_rank, &first_bad, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD);
    if (first_bad >= 0) {
        if (s != KDRT_OK) fprintf(stderr, "kdrender-mpi: rank %d: %s\n", g_rank, err);
        kdrt_tree_release(tree);
        return finish(EXIT_INPUT);
    }
    double t_load = cli_now() - t0;
    kdrt_scene *scene = kdrt_tree_scene(tree);
    kdrt_scene_info si;
    kdrt_scene_get_info(scene, &si);

    /* Camera, as kdrender sets it up: explicit, or fitted looking from +z and a little above. */
    int code = 0;
    kdrt_camera *cam = NULL;
    kdrt_mpi_view *views = NULL;
    uint32_t nframes = frames > 0 ? (uint32_t)frames : 1;
    if ((!have_eye || fit) && si.triangle_count == 0) {
        SAY("kdrender-mpi: %s: the scene has no triangles\n", input);
        code = EXIT_INPUT;
        goto out;
    }
    if (!have_eye) {
        float c[3], d[3] = {0, 0.35f, 1};
        for (int i = 0; i < 3; i++) c[i] = 0.5f * (si.bounds_min[i] + si.bounds_max[i]);
        for (int i = 0; i < 3; i++) eye[i] = c[i] + d[i];
        memcpy(look, c, sizeof c);
    }
    if (kdrt_camera_create(eye, look, up, fov, (uint32_t)width, (uint32_t)height, &cam) != KDRT_OK ||
        ((!have_eye || fit) && kdrt_camera_fit_scene(cam, scene) != KDRT_OK) ||
        (have_orbit && (kdrt_camera_orbit(cam, NULL, KDRT_DIRECTION_RIGHT, orbit[0]) != KDRT_OK ||
                        kdrt_camera_orbit(cam, NULL, KDRT_DIRECTION_UP, orbit[1]) != KDRT_OK))) {
        SAY("kdrender-mpi: camera: %s\n", kdrt_last_error());
        code = EXIT_USAGE;
        goto out;
    }
    /* The orbit path, computed incrementally exactly as kdrender does (frame k = k successive
     * orbits), on every rank: the same binary gives the same floats, and no camera is sent. */
    views = malloc(nframes * sizeof *views);
    if (!views) {
        SAY("kdrender-mpi: out of memory\n");
        code = EXIT_OTHER;
        goto out;
    }
    for (uint32_t f = 0; f < nframes; f++) {
        if (f > 0 && kdrt_camera_orbit(cam, NULL, KDRT_DIRECTION_RIGHT, 360.0f / (float)nframes) != KDRT_OK) {
            SAY("kdrender-mpi: camera path: %s\n", kdrt_last_error());
            code = EXIT_OTHER;
            goto out;
        }
        kdrt_camera_get_view(cam, views[f].eye, views[f].look_at, views[f].up);
    }
    kdrt_camera_set_view(cam, views[0].eye, views[0].look_at, views[0].up);

    /* Settings every rank must share: everything that changes pixels or file names. */
    uint64_t h = KDRT_MPI_HASH_INIT;
    kdrt_render_options hopt = opt;
    hopt.threads = 0;
    h = kdrt_mpi_hash(h, &hopt, sizeof hopt);
    h = kdrt_mpi_hash(h, views, nframes * sizeof *views);
    h = kdrt_mpi_hash(h, &fov, sizeof fov);
    long dims[6] = {width, height, frames, mpi_tile, prepass, prefetch};
    h = kdrt_mpi_hash(h, dims, sizeof dims);
    h = kdrt_mpi_hash(h, output, strlen(output));
    for (uint32_t l = 0; l < si.light_count; l++) {
        kdrt_light light;
        if (kdrt_scene_get_light(scene, l, &light) == KDRT_OK) h = kdrt_mpi_hash(h, &light, sizeof light);
    }
    if (kdrt_mpi_check_inputs(MPI_COMM_WORLD, tree, h) != 0) {
        SAY("kdrender-mpi: %s\n", kdrt_mpi_last_error());
        code = EXIT_INPUT;
        goto out;
    }

    kdrt_mpi_stats st;
    memset(&st, 0, sizeof st);
    int rc;
    char journal_buf[4096];
    if (frames > 0) {
        if (!journal) {
            snprintf(journal_buf, sizeof journal_buf, "%s.journal", output);
            journal = journal_buf;
        }
        kdrt_mpi_frames job;
        memset(&job, 0, sizeof job);
        job.tree = tree;
        job.views = views;
        job.count = nframes;
        job.first_number = 1;
        job.fov = fov;
        job.width = (uint32_t)width;
        job.height = (uint32_t)height;
        job.options = opt;
        job.output = output;
        job.journal = journal;
        job.force = force;
        job.quiet = quiet || json;
        job.prefetch = prefetch ? (uint32_t)prefetch : 1;
        rc = kdrt_mpi_render_frames(MPI_COMM_WORLD, &job, &st);
        if (rc == -3) {
            /* mpirun is stopping the job (a rank died or the user interrupted): rank 0 has listed
             * the unfinished frames; MPI_Finalize would wait for dead peers. */
            fflush(stderr);
            _Exit(EXIT_UNFINISHED);
        }
        if (rc == -1) SAY("kdrender-mpi: %s\n", kdrt_mpi_last_error());
        code = rc == 0 ? 0 : rc == 1 ? EXIT_UNFINISHED : EXIT_OTHER;
    } else {
        kdrt_mpi_image job;
        memset(&job, 0, sizeof job);
        job.tree = tree;
        job.camera = cam;
        job.options = opt;
        job.tile = (uint32_t)mpi_tile;
        job.prepass = (uint32_t)prepass;
        job.output = output;
        job.quiet = quiet || json;
        job.prefetch = prefetch ? (uint32_t)prefetch : 2;
        rc = kdrt_mpi_render_image(MPI_COMM_WORLD, &job, &st, NULL);
        if (rc != 0) SAY("kdrender-mpi: %s\n", kdrt_mpi_last_error());
        code = rc == 0 ? 0 : rc == -2 ? EXIT_OUTPUT : rc == 1 ? EXIT_UNFINISHED : EXIT_OTHER;
        if (rc == 0 && g_rank == 0 && !quiet && !json)
            fprintf(stderr, "kdrender-mpi: wrote %s (%ldx%ld, %u tiles on %d ranks, %.3f s)\n", output,
                    width, height, st.items, size, st.seconds);
    }
    if (g_rank == 0 && json) {
        uint32_t items = st.items_done ? st.items_done : 1;
        printf("{\"mode\": \"%s\", \"ranks\": %d, \"threads_per_rank\": %d, \"width\": %ld, \"height\": %ld,"
               " \"items\": %u, \"items_done\": %u, \"items_skipped\": %u, \"items_failed\": %u,"
               " \"load_seconds\": %.6f, \"seconds\": %.6f, \"prepass_seconds\": %.6f,"
               " \"render_seconds\": %.6f, \"wait_seconds\": %.6f, \"serve_seconds\": %.6f, \"cpu_seconds\": %.6f, \"write_seconds\": %.6f, \"rays\": %llu, \"messages\": %llu, \"bytes\": %llu,"
               " \"result_bytes\": %llu, \"bytes_per_item\": %.1f, \"control_bytes_per_item\": %.1f,"
               " \"per_rank_items\": [",
               frames > 0 ? "frames" : "image", size, opt.threads, width, height, st.items, st.items_done,
               st.items_skipped, st.items_failed, t_load, st.seconds, st.prepass_seconds, st.render_seconds,
               st.wait_seconds, st.serve_seconds, st.cpu_seconds, st.write_seconds,
               (unsigned long long)st.rays, (unsigned long long)st.messages, (unsigned long long)st.bytes,
               (unsigned long long)st.result_bytes, (double)st.bytes / items,
               (double)(st.bytes - st.result_bytes) / items);
        for (int r = 0; r < size && r < 256; r++) printf("%s%u", r ? ", " : "", st.per_rank_items[r]);
        printf("], \"exit\": %d}\n", code);
    }
out:
    free(views);
    kdrt_camera_release(cam);
    kdrt_tree_release(tree);
    return finish(code);
}
