/* kdbuild - build an SAH kD-tree from an OBJ scene and save it as a .kdtree file; describe or
 * verify such files. A thin main() over include/kdrt.h.
 *
 * Exit codes (also in --help):
 *   0  success
 *   1  usage error (unknown option, bad value, missing argument)
 *   2  input error: the OBJ (or the .kdtree given to --info/--verify) cannot be read or parsed
 *   3  output error: the .kdtree cannot be written (unwritable directory, disk full, ...)
 *   4  invalid .kdtree file (--info/--verify: format, version or checksum error)
 *   5  other failure (out of memory, build error) */
#include "cli.h"
#include "kdrt.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { EXIT_USAGE = 1, EXIT_INPUT = 2, EXIT_OUTPUT = 3, EXIT_INVALID = 4, EXIT_OTHER = 5 };

static void usage(FILE *f)
{
    kdrt_build_options defaults; /* the help states the library's own defaults */
    kdrt_build_options_init(&defaults);
    fprintf(f,
            "usage: kdbuild INPUT.obj[.gz] -o OUTPUT.kdtree [options]\n"
            "       kdbuild --info FILE.kdtree [--json]\n"
            "       kdbuild --verify FILE.kdtree\n"
            "\n"
            "Build an SAH kD-tree over the triangles of a Wavefront OBJ scene and save it, with the\n"
            "scene, as a .kdtree file (spec/kdtree-format.md) that kdrt_tree_load() maps in place.\n"
            "\n"
            "options:\n"
            "  -o, --output FILE      the .kdtree file to write (replaced atomically)\n"
            "  --threads N            build threads, 0 = all cores (the file does not depend on it)\n"
            "  --cost-traversal X     SAH cost of a traversal step (default %g)\n"
            "  --cost-intersect X     SAH cost of a triangle test (default %g)\n"
            "  --empty-bonus X        SAH bonus for cutting off empty space, in [0, 1) (default %g)\n"
            "  --max-depth N          maximum depth, 0 = automatic, at most 64\n"
            "  --min-leaf N           never split nodes with at most N triangles (default 0)\n"
            "  -q, --quiet            no progress bar and no summary\n"
            "  --json                 print the statistics (or --info) as JSON on stdout\n"
            "  --info FILE            verify FILE and print its header, sections and statistics\n"
            "  --verify FILE          run every check of the loader; exit status 0 only if valid\n"
            "  -h, --help             this help\n"
            "  --version              library and file format versions\n"
            "\n"
            "exit status: 0 ok, 1 usage error, 2 input error (missing or malformed input),\n"
            "3 output error (unwritable output, disk full), 4 invalid .kdtree file, 5 other failure\n",
            (double)defaults.cost_traversal, (double)defaults.cost_intersect,
            (double)defaults.empty_bonus);
}

static int fail(int code, const char *what)
{
    fprintf(stderr, "kdbuild: %s%s%s\n", what ? what : "", what ? ": " : "", kdrt_last_error());
    return code;
}

static int file_status_exit(kdrt_status s)
{
    if (s == KDRT_ERR_IO || s == KDRT_ERR_INVALID_ARGUMENT) return EXIT_INPUT;
    if (s == KDRT_ERR_FORMAT || s == KDRT_ERR_VERSION || s == KDRT_ERR_CHECKSUM ||
        s == KDRT_ERR_UNSUPPORTED || s == KDRT_ERR_LIMIT)
        return EXIT_INVALID;
    return EXIT_OTHER;
}

static int do_info(const char *path, bool json)
{
    size_t needed = 0;
    kdrt_status s = kdrt_tree_file_info(path, json ? KDRT_FILE_INFO_JSON : 0, NULL, 0, &needed);
    if (s != KDRT_OK) return fail(file_status_exit(s), NULL);
    char *buf = malloc(needed);
    if (!buf) {
        fprintf(stderr, "kdbuild: out of memory\n");
        return EXIT_OTHER;
    }
    s = kdrt_tree_file_info(path, json ? KDRT_FILE_INFO_JSON : 0, buf, needed, NULL);
    if (s != KDRT_OK) {
        free(buf);
        return fail(file_status_exit(s), NULL);
    }
    if (!json) printf("file        %s\n", path);
    fputs(buf, stdout);
    free(buf);
    return 0;
}

static int do_verify(const char *path, bool quiet)
{
    double t0 = cli_now();
    kdrt_status s = kdrt_tree_verify_file(path);
    if (s != KDRT_OK) {
        fprintf(stderr, "kdbuild: %s: %s\n", kdrt_status_name(s), kdrt_last_error());
        return file_status_exit(s);
    }
    if (!quiet) printf("%s: OK (verified in %.3f s)\n", path, cli_now() - t0);
    return 0;
}

static int on_progress(void *user, double fraction)
{
    cli_progress_update(user, fraction);
    return 0;
}

int main(int argc, char **argv)
{
    const char *input = NULL, *output = NULL, *info = NULL, *verify = NULL;
    bool quiet = false, json = false;
    kdrt_build_options opt;
    kdrt_build_options_init(&opt);
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = NULL;
        int r;
        long n;
        if (!strcmp(a, "-h") || !strcmp(a, "--help")) {
            usage(stdout);
            return 0;
        } else if (!strcmp(a, "--version")) {
            printf("kdbuild (libkdrt) %s, .kdtree format %d.%d\n", kdrt_version_string(),
                   KDRT_FILE_VERSION_MAJOR, KDRT_FILE_VERSION_MINOR);
            return 0;
        } else if (!strcmp(a, "-q") || !strcmp(a, "--quiet")) {
            quiet = true;
        } else if (!strcmp(a, "--json")) {
            json = true;
        } else if ((r = cli_option_value2(argc, argv, &i, "-o", "--output", &v)) != 0) {
            if (r < 0) goto missing;
            output = v;
        } else if ((r = cli_option_value(argc, argv, &i, "--info", &v)) != 0) {
            if (r < 0) goto missing;
            info = v;
        } else if ((r = cli_option_value(argc, argv, &i, "--verify", &v)) != 0) {
            if (r < 0) goto missing;
            verify = v;
        } else if ((r = cli_option_value(argc, argv, &i, "--threads", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 0, 1024, &n)) goto bad;
            opt.threads = (int32_t)n;
        } else if ((r = cli_option_value(argc, argv, &i, "--cost-traversal", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_float(v, 1e-6f, 1e6f, &opt.cost_traversal)) goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--cost-intersect", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_float(v, 1e-6f, 1e6f, &opt.cost_intersect)) goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--empty-bonus", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_float(v, 0.0f, 0.999999f, &opt.empty_bonus)) goto bad;
        } else if ((r = cli_option_value(argc, argv, &i, "--max-depth", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 0, 64, &n)) goto bad;
            opt.max_depth = (uint32_t)n;
        } else if ((r = cli_option_value(argc, argv, &i, "--min-leaf", &v)) != 0) {
            if (r < 0) goto missing;
            if (!cli_parse_long(v, 0, 1000000, &n)) goto bad;
            opt.min_leaf_size = (uint32_t)n;
        } else if (!cli_input_argument(stderr, "kdbuild", a, &input)) {
            return EXIT_USAGE;
        }
        continue;
    missing:
        return cli_option_error(stderr, "kdbuild", a, v, true);
    bad:
        return cli_option_error(stderr, "kdbuild", a, v, false);
    }
    if ((info != NULL) + (verify != NULL) + (input != NULL) != 1) {
        fprintf(stderr, "kdbuild: give exactly one of INPUT.obj, --info FILE or --verify FILE\n");
        usage(stderr);
        return EXIT_USAGE;
    }
    if (info) return do_info(info, json);
    if (verify) return do_verify(verify, quiet);
    if (!output) {
        fprintf(stderr, "kdbuild: no output file (-o OUTPUT.kdtree)\n");
        return EXIT_USAGE;
    }

    double t0 = cli_now();
    kdrt_scene *scene = NULL;
    kdrt_status s = kdrt_scene_load(input, NULL, &scene);
    if (s != KDRT_OK) return fail(s == KDRT_ERR_OUT_OF_MEMORY ? EXIT_OTHER : EXIT_INPUT, NULL);
    double t_load = cli_now() - t0;
    kdrt_scene_info si;
    kdrt_scene_get_info(scene, &si);

    cli_progress bar;
    cli_progress_init(&bar, "building", quiet || json);
    opt.progress = on_progress;
    opt.progress_user = &bar;
    kdrt_tree *tree = NULL;
    double t1 = cli_now();
    s = kdrt_tree_build(scene, &opt, &tree);
    double t_build = cli_now() - t1;
    cli_progress_done(&bar);
    kdrt_scene_release(scene); /* the tree keeps it */
    if (s != KDRT_OK) return fail(EXIT_OTHER, "build failed");

    double t2 = cli_now();
    s = kdrt_tree_save(tree, output);
    double t_save = cli_now() - t2;
    if (s != KDRT_OK) {
        kdrt_tree_release(tree);
        return fail(s == KDRT_ERR_OUT_OF_MEMORY ? EXIT_OTHER : EXIT_OUTPUT, NULL);
    }
    kdrt_tree_stats st;
    kdrt_tree_get_stats(tree, &st);
    uint64_t hash = 0;
    kdrt_tree_scene_hash(tree, &hash);
    FILE *f = fopen(output, "rb");
    long file_size = -1;
    if (f) {
        fseek(f, 0, SEEK_END);
        file_size = ftell(f);
        fclose(f);
    }
    kdrt_tree_release(tree);

    if (json) {
        printf("{\n  \"input\": ");
        cli_json_string(stdout, input);
        printf(",\n  \"output\": ");
        cli_json_string(stdout, output);
        printf(",\n  \"file_size\": %ld,\n  \"scene_hash\": \"%016llx\",\n", file_size,
               (unsigned long long)hash);
        printf("  \"scene\": {\"triangles\": %llu, \"vertices\": %llu, \"normals\": %llu, "
               "\"texcoords\": %llu, \"materials\": %u, \"lights\": %u},\n",
               (unsigned long long)si.triangle_count, (unsigned long long)si.vertex_count,
               (unsigned long long)si.normal_count, (unsigned long long)si.texcoord_count,
               si.material_count, si.light_count);
        printf("  \"options\": {\"threads\": %d, \"cost_traversal\": %.9g, \"cost_intersect\": %.9g, "
               "\"empty_bonus\": %.9g, \"max_depth\": %u, \"min_leaf_size\": %u},\n",
               (int)opt.threads, (double)opt.cost_traversal, (double)opt.cost_intersect,
               (double)opt.empty_bonus, opt.max_depth, opt.min_leaf_size);
        printf("  \"stats\": {\"node_count\": %llu, \"leaf_count\": %llu, \"empty_leaf_count\": %llu, "
               "\"triangle_refs\": %llu, \"bytes\": %llu, \"max_depth\": %u, "
               "\"average_leaf_depth\": %.9g, \"average_leaf_triangles\": %.9g, \"sah_cost\": %.9g},\n",
               (unsigned long long)st.node_count, (unsigned long long)st.leaf_count,
               (unsigned long long)st.empty_leaf_count, (unsigned long long)st.triangle_refs,
               (unsigned long long)st.bytes, st.max_depth, st.average_leaf_depth,
               st.average_leaf_triangles, st.sah_cost);
        printf("  \"seconds\": {\"load\": %.6f, \"build\": %.6f, \"save\": %.6f}\n}\n", t_load,
               t_build, t_save);
    } else if (!quiet) {
        char b1[32], b2[32];
        printf("scene   %s: %llu triangles, %llu vertices, %u materials (read in %.2f s)\n", input,
               (unsigned long long)si.triangle_count, (unsigned long long)si.vertex_count,
               si.material_count, t_load);
        printf("tree    %llu nodes, %llu leaves (%llu empty), %llu triangle refs, max depth %u\n",
               (unsigned long long)st.node_count, (unsigned long long)st.leaf_count,
               (unsigned long long)st.empty_leaf_count, (unsigned long long)st.triangle_refs,
               st.max_depth);
        printf("        %.2f triangles per non-empty leaf, average leaf depth %.1f, SAH cost %.2f, %s\n",
               st.average_leaf_triangles, st.average_leaf_depth, st.sah_cost,
               cli_format_size(st.bytes, b1, sizeof b1));
        printf("        built in %.2f s\n", t_build);
        printf("wrote   %s (%s, scene hash %016llx) in %.2f s\n", output,
               cli_format_size(file_size > 0 ? (uint64_t)file_size : 0, b2, sizeof b2),
               (unsigned long long)hash, t_save);
    }
    return 0;
}
