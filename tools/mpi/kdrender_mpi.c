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
#include "../view_opts.h"
#include "kdrt.h"
#include "kdrt_mpi.h"

#include <mpi.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { EXIT_USAGE = 1, EXIT_INPUT = 2, EXIT_OUTPUT = 3, EXIT_UNFINISHED = 4, EXIT_OTHER = 5 };

static int g_rank;

static void usage(FILE *f, const view_opts *d)
{
    fprintf(f,
            "usage: mpirun -np N kdrender-mpi INPUT.kdtree -o OUTPUT(.png|.ppm|.pfm) [options]\n"
            "\n"
            "Render a frame sequence (--frames N) or one large image over MPI ranks. Rank 0 hands\n"
            "out frames or tiles on request and renders too; each rank uses --threads threads.\n"
            "\n"
            "kdrender options (same meaning and defaults; --threads is per rank):\n"
            "  -o, --output FILE        .png / .ppm (8-bit sRGB) or .pfm (linear float), by extension\n"
            "  --frames N               a frame sequence orbiting 360/N degrees each (NAME_0001.EXT ...)\n");
    view_opts_usage(f, VO_SIZE | VO_CAMERA | VO_LIGHTS | VO_MATERIALS | VO_AA | VO_SHADING | VO_TILES, d);
    fputs("  -q, --quiet\n"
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
          "4 unfinished (failed or interrupted: rerun to complete), 5 other\n", f);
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

    const unsigned groups = VO_SIZE | VO_CAMERA | VO_LIGHTS | VO_MATERIALS | VO_SHADING | VO_AA | VO_TILES;
    FILE *msg = g_rank == 0 ? stderr : NULL;   /* rank 0 reports */
    const char *input = NULL, *output = NULL, *journal = NULL;
    bool quiet = false, json = false, force = false;
    long frames = 0, mpi_tile = 128, prepass = 8, prefetch = 0;
    view_opts vo;
    view_opts_init(&vo, "kdrender-mpi", 640, 480, 65536);
    kdrt_render_options opt;
    kdrt_render_options_init(&opt);
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = NULL;
        int r;
        if (!strcmp(a, "-h") || !strcmp(a, "--help")) {
            if (g_rank == 0) usage(stdout, &vo);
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
        } else if ((r = view_opts_parse(&vo, &opt, groups, argc, argv, &i, &v, msg)) != 0) {
            if (r == -1) goto missing;
            if (r == -2) goto bad;
            if (r == -3) return finish(EXIT_USAGE);
        } else if ((r = cli_option_value2(argc, argv, &i, "-o", "--output", &v)) != 0) {
            if (r < 0) goto missing;
            output = v;
        } else if ((r = cli_option_value(argc, argv, &i, "--journal", &v)) != 0) {
            if (r < 0) goto missing;
            journal = v;
        } else if ((r = cli_option_value(argc, argv, &i, "--frames", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 1, 100000, &frames)) goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--mpi-tile", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 1, 4096, &mpi_tile)) goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--prepass", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 0, 256, &prepass)) goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--prefetch", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 1, 64, &prefetch)) goto bad;
        } else if (!cli_input_argument(msg, "kdrender-mpi", a, &input)) {
            return finish(EXIT_USAGE);
        }
        continue;
    missing:
        return finish(cli_option_error(msg, "kdrender-mpi", a, v, true));
    bad:
        return finish(cli_option_error(msg, "kdrender-mpi", a, v, false));
    }
    if (!input || !output) {
        SAY("kdrender-mpi: %s\n", !input ? "no input .kdtree" : "no output image (-o OUTPUT.png)");
        return finish(EXIT_USAGE);
    }
    if (!cli_ends_with(input, ".kdtree")) {
        SAY("kdrender-mpi: '%s': the input must be a .kdtree file (make one with kdbuild), which"
            " every rank memory-maps\n", input);
        return finish(EXIT_USAGE);
    }
    if (!cli_ends_with(output, ".png") && !cli_ends_with(output, ".ppm") && !cli_ends_with(output, ".pfm")) {
        SAY("kdrender-mpi: output '%s' must end in .png, .ppm or .pfm\n", output);
        return finish(EXIT_USAGE);
    }
    if (view_opts_check(&vo, msg)) return finish(EXIT_USAGE);
    const long width = vo.width, height = vo.height;
    const float fov = vo.fov;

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

    /* --material and --light, applied by every rank to its own mapped scene in the same order,
     * so all ranks (and kdrender with the same flags) render the same scene; the settings hash
     * below covers the result. A failure is the same on every rank: the flags are the same. */
    int code = view_opts_apply_scene(&vo, scene, msg);
    kdrt_camera *cam = NULL;
    kdrt_mpi_view *views = NULL;
    uint32_t nframes = frames > 0 ? (uint32_t)frames : 1;
    if (code != 0) goto out;
    kdrt_scene_info si;
    kdrt_scene_get_info(scene, &si);

    /* The start camera, as kdrender sets it up. */
    if ((code = view_opts_camera(&vo, scene, input, &cam, msg)) != 0) goto out;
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
    for (uint32_t m = 0; m < si.material_count; m++) {
        kdrt_material mat;
        if (kdrt_scene_get_material(scene, m, &mat) == KDRT_OK) h = kdrt_mpi_hash(h, &mat, sizeof mat);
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
