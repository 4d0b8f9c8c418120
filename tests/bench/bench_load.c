/* bench_load.c - .kdtree load time (mapping + full verification) against build time.
 *
 *     bench_load [-r RUNS] [-t THREADS] [-d TMPDIR] SCENE.obj[.gz] ...
 *     bench_load            (bunny, dragon, sibenik, showcase, dragon-1600k from $KDRT_SCENES)
 *
 * For each scene: one build with the default options (THREADS, 0 = all cores), one save, then
 * RUNS loads of the saved file (median and minimum reported). The page cache is warm: the file
 * was just written and is re-read from memory, so the figure is the reader's own cost (mmap with
 * MAP_POPULATE, every checksum, every structural check), not the disk's. The CPU time of the
 * load (all threads, CLOCK_PROCESS_CPUTIME_ID) is given too: on a busy machine the wall time
 * mostly measures waiting for a core. Public API only. */
#define _POSIX_C_SOURCE 200809L
#include "kdrt.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static double cpu_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

static int bench(const char *obj, int runs, int threads, const char *tmpdir)
{
    kdrt_scene *scene = NULL;
    if (kdrt_scene_load(obj, NULL, &scene) != KDRT_OK) {
        fprintf(stderr, "bench_load: %s\n", kdrt_last_error());
        return 1;
    }
    kdrt_scene_info info;
    kdrt_scene_get_info(scene, &info);
    kdrt_build_options o;
    kdrt_build_options_init(&o);
    o.threads = threads;
    kdrt_tree *tree = NULL;
    double t0 = now();
    if (kdrt_tree_build(scene, &o, &tree) != KDRT_OK) {
        fprintf(stderr, "bench_load: build: %s\n", kdrt_last_error());
        return 1;
    }
    double build = now() - t0;
    kdrt_scene_release(scene);
    char path[4096];
    snprintf(path, sizeof path, "%s/bench_load-%ld.kdtree", tmpdir, (long)getpid());
    t0 = now();
    if (kdrt_tree_save(tree, path) != KDRT_OK) {
        fprintf(stderr, "bench_load: save: %s\n", kdrt_last_error());
        return 1;
    }
    double save = now() - t0;
    kdrt_tree_release(tree);
    struct stat sb;
    stat(path, &sb);
    double *t = calloc((size_t)runs, sizeof *t), *cpu = calloc((size_t)runs, sizeof *cpu);
    for (int i = 0; i < runs; i++) {
        kdrt_tree *loaded = NULL;
        double c0 = cpu_now();
        t0 = now();
        kdrt_status st = kdrt_tree_load(path, &loaded);
        t[i] = now() - t0;
        cpu[i] = cpu_now() - c0;
        if (st != KDRT_OK) {
            fprintf(stderr, "bench_load: load: %s\n", kdrt_last_error());
            return 1;
        }
        kdrt_tree_release(loaded);
    }
    qsort(t, (size_t)runs, sizeof *t, cmp_double);
    qsort(cpu, (size_t)runs, sizeof *cpu, cmp_double);
    double median = t[runs / 2], best = t[0];
    const char *name = strrchr(obj, '/') ? strrchr(obj, '/') + 1 : obj;
    printf("| %-24s | %9llu | %8.2f | %8.1f | %7.3f | %8.1f | %8.1f | %8.1f | %7.0fx |\n", name,
           (unsigned long long)info.triangle_count, build, (double)sb.st_size / 1048576.0, save,
           1e3 * median, 1e3 * best, 1e3 * cpu[runs / 2], build / median);
    fflush(stdout);
    free(t);
    free(cpu);
    unlink(path);
    return 0;
}

int main(int argc, char **argv)
{
    int runs = 10, threads = 0, first = 1;
    const char *tmpdir = getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp";
    while (first < argc && argv[first][0] == '-') {
        if (!strcmp(argv[first], "-r") && first + 1 < argc) runs = atoi(argv[++first]);
        else if (!strcmp(argv[first], "-t") && first + 1 < argc) threads = atoi(argv[++first]);
        else if (!strcmp(argv[first], "-d") && first + 1 < argc) tmpdir = argv[++first];
        else {
            fprintf(stderr, "usage: bench_load [-r RUNS] [-t THREADS] [-d TMPDIR] SCENE.obj ...\n");
            return 1;
        }
        first++;
    }
    if (runs < 1) runs = 1;
    printf("| scene | triangles | build s | file MiB | save s | load ms (median of %d) | load ms (min) | load CPU ms (median, all threads) | build/load |\n", runs);
    printf("|---|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    int status = 0;
    if (first < argc) {
        for (int i = first; i < argc; i++) status |= bench(argv[i], runs, threads, tmpdir);
        return status;
    }
    static const char *defaults[] = {"stanford-bunny.obj", "dragon.obj", "sibenik/sibenik.obj",
                                     "showcase/showcase.obj.gz", "dragon-1600k.obj.gz"};
    const char *dir = getenv("KDRT_SCENES") ? getenv("KDRT_SCENES") : "../shared/scenes";
    for (size_t i = 0; i < sizeof defaults / sizeof *defaults; i++) {
        char path[4096];
        snprintf(path, sizeof path, "%s/%s", dir, defaults[i]);
        status |= bench(path, runs, threads, tmpdir);
    }
    return status;
}
