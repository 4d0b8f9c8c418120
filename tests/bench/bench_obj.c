/* bench_obj.c - OBJ loading throughput: MB/s of OBJ text, median of N runs, on the calling
 * thread (the loader is single-threaded).
 *
 *     bench_obj FILE.obj[.gz] [runs]
 *
 * For a gzip file the rate is given both per byte of uncompressed text and per byte read. */
#define _POSIX_C_SOURCE 200809L
#include "kdrt.h"

#include <stdio.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <time.h>
#include <zlib.h>

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* Bytes of text the parser sees: the file size, or the inflated size of a gzip file. */
static double text_bytes(const char *path, double *file_bytes)
{
    struct stat sb;
    if (stat(path, &sb) != 0) return -1;
    *file_bytes = (double)sb.st_size;
    gzFile gz = gzopen(path, "rb"); /* reads plain files transparently too */
    if (!gz) return -1;
    static char buf[1 << 16];
    double total = 0;
    int n;
    while ((n = gzread(gz, buf, sizeof buf)) > 0) total += n;
    gzclose(gz);
    return n < 0 ? -1 : total;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: %s FILE.obj[.gz] [runs]\n", argv[0]);
        return 2;
    }
    const char *path = argv[1];
    int runs = argc > 2 ? atoi(argv[2]) : 3;
    if (runs < 1 || runs > 100) runs = 3;
    double file_bytes = 0, bytes = text_bytes(path, &file_bytes);
    if (bytes < 0) {
        fprintf(stderr, "%s: cannot read\n", path);
        return 1;
    }
    double *secs = calloc((size_t)runs, sizeof *secs);
    kdrt_scene_info info = {0};
    for (int i = 0; i < runs; i++) {
        kdrt_scene *scene = NULL;
        double t0 = now();
        kdrt_status st = kdrt_scene_load(path, NULL, &scene);
        secs[i] = now() - t0;
        if (st != KDRT_OK) {
            fprintf(stderr, "%s: %s\n", kdrt_status_name(st), kdrt_last_error());
            free(secs);
            return 1;
        }
        kdrt_scene_get_info(scene, &info);
        kdrt_scene_release(scene);
    }
    qsort(secs, (size_t)runs, sizeof *secs, cmp_double);
    double median = secs[runs / 2];
    printf("file %s\n", path);
    printf("triangles %llu vertices %llu normals %llu texcoords %llu materials %u\n",
           (unsigned long long)info.triangle_count, (unsigned long long)info.vertex_count,
           (unsigned long long)info.normal_count, (unsigned long long)info.texcoord_count,
           info.material_count);
    printf("median of %d: %.3f s, %.1f MB/s of OBJ text (%.1f MB)", runs, median, bytes / median / 1e6,
           bytes / 1e6);
    if (file_bytes != bytes) printf(", %.1f MB/s of file read (%.1f MB)", file_bytes / median / 1e6, file_bytes / 1e6);
    printf("\n");
    free(secs);
    return 0;
}
