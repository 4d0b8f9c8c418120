/* fuzz_util.h - helpers shared by the libFuzzer targets: a private scratch folder per process
 * (on tmpfs when there is one) into which each input is written before the library reads it
 * through its ordinary path-based entry points. Helpers that not every target uses are inline,
 * so that -Wall builds of one target (tests/fuzz/meson.build) do not warn. */
#ifndef KDRT_FUZZ_UTIL_H
#define KDRT_FUZZ_UTIL_H

#include "kdrt.h"

#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static char fuzz_dir[256];

static void fuzz_cleanup(void);

/* Create the scratch folder once (LLVMFuzzerInitialize); every process of -jobs/-fork has its own. */
static void fuzz_make_dir(const char *tag)
{
    const char *roots[] = {"/dev/shm", getenv("TMPDIR"), "/tmp"};
    for (size_t i = 0; i < sizeof roots / sizeof roots[0]; i++) {
        if (!roots[i]) continue;
        snprintf(fuzz_dir, sizeof fuzz_dir, "%s/kdrt-fuzz-%s-XXXXXX", roots[i], tag);
        if (mkdtemp(fuzz_dir)) {
            atexit(fuzz_cleanup);
            return;
        }
    }
    perror("fuzz: mkdtemp");
    abort();
}

static void fuzz_path(char *buf, size_t size, const char *name)
{
    snprintf(buf, size, "%s/%s", fuzz_dir, name);
}

/* Replace the file's content with data (no temp+rename: only this process reads it). */
static void fuzz_write(const char *path, const void *data, size_t size)
{
    int fd = open(path, O_WRONLY | O_CREAT | O_TRUNC, 0600);
    if (fd < 0) {
        perror(path);
        abort();
    }
    const char *p = data;
    while (size) {
        ssize_t n = write(fd, p, size);
        if (n <= 0) {
            perror(path);
            abort();
        }
        p += n;
        size -= (size_t)n;
    }
    close(fd);
}

static const char *fuzz_names[8];
static int fuzz_name_count;

static void fuzz_remember(const char *name) { fuzz_names[fuzz_name_count++] = name; }

static void fuzz_cleanup(void)
{
    char p[512];
    for (int i = 0; i < fuzz_name_count; i++) {
        fuzz_path(p, sizeof p, fuzz_names[i]);
        unlink(p);
    }
    rmdir(fuzz_dir);
}

/* Warnings must be NUL-terminated "file:line: text"; reading them all lets ASan check that. */
static inline void fuzz_warning(void *user, const char *message)
{
    size_t *total = user;
    *total += strlen(message);
}

/* A status the documentation allows a loader to return; anything else is a bug. */
static void fuzz_check_status(kdrt_status st, const kdrt_status *allowed, size_t n)
{
    if (st == KDRT_OK) return;
    for (size_t i = 0; i < n; i++)
        if (st == allowed[i]) {
            if (!kdrt_last_error()[0]) {
                fprintf(stderr, "fuzz: %s without a message\n", kdrt_status_name(st));
                abort();
            }
            return;
        }
    fprintf(stderr, "fuzz: undocumented status %s: %s\n", kdrt_status_name(st), kdrt_last_error());
    abort();
}

/* Trace a few rays through a tree's box and check the answers are self-consistent: a closest
 * hit lies in [tnear, tfar] and is also found by the any-hit query. */
static inline void fuzz_query(const kdrt_tree *tree)
{
    kdrt_scene_info info;
    if (kdrt_scene_get_info(kdrt_tree_scene(tree), &info) != KDRT_OK) abort();
    float c[3], ext = 0;
    for (int k = 0; k < 3; k++) {
        float lo = info.bounds_min[k], hi = info.bounds_max[k];
        if (!(lo <= hi)) lo = hi = 0;
        c[k] = lo * 0.5f + hi * 0.5f;
        if (hi - lo > ext) ext = hi - lo;
    }
    if (!(ext > 0) || ext > 1e30f) ext = 1;
    static const float dirs[8][3] = {{1, 0.1f, 0.2f},  {-1, 0.3f, -0.2f}, {0.05f, 1, 0.1f},
                                     {0.2f, -1, 0.3f}, {0.1f, 0.2f, 1},   {-0.3f, 0.1f, -1},
                                     {1, 1, 1},        {-1, -1, 0.5f}};
    for (int i = 0; i < 8; i++) {
        kdrt_ray ray;
        for (int k = 0; k < 3; k++) {
            ray.org[k] = c[k] - dirs[i][k] * ext;
            ray.dir[k] = dirs[i][k];
        }
        ray.tnear = 0;
        ray.tfar = INFINITY;
        kdrt_hit hit;
        int32_t occ = -1;
        if (kdrt_tree_intersect(tree, &ray, &hit) != KDRT_OK) abort();
        if (kdrt_tree_occluded(tree, &ray, &occ) != KDRT_OK) abort();
        if (hit.prim != KDRT_INVALID_ID) {
            if (hit.prim >= info.triangle_count || !(hit.t >= ray.tnear && hit.t <= ray.tfar) ||
                occ != 1) {
                fprintf(stderr, "fuzz: inconsistent hit prim %u t %g occluded %d\n", hit.prim,
                        (double)hit.t, (int)occ);
                abort();
            }
        }
    }
}

#endif
