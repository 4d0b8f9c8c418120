/* testutil.c - locating shared scenes and temporary files for the unit tests. */
#include "testutil.h"

#include <stdio.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

const char *kdrt_test_scene_path(const char *name, char *buf, size_t size)
{
    const char *dir = getenv("KDRT_SCENES");
    char fallback[4096];
    if (!dir || !*dir) {
        const char *root = getenv("KDRT_SOURCE_ROOT");
        snprintf(fallback, sizeof fallback, "%s/../shared/scenes", root ? root : ".");
        dir = fallback;
    }
    snprintf(buf, size, "%s/%s", dir, name);
    struct stat st;
    if (stat(buf, &st) != 0) {
        fprintf(stderr, "SKIP: shared scene %s not found (set KDRT_SCENES or clone ../shared)\n", buf);
        return NULL;
    }
    return buf;
}

const char *kdrt_test_source_path(const char *name, char *buf, size_t size)
{
    const char *root = getenv("KDRT_SOURCE_ROOT");
    snprintf(buf, size, "%s/%s", root ? root : ".", name);
    return buf;
}

const char *kdrt_test_tmpdir(void)
{
    static char dir[256];
    if (!dir[0]) {
        const char *base = getenv("TMPDIR");
        snprintf(dir, sizeof dir, "%s/kdrt-test-XXXXXX", base && *base ? base : "/tmp");
        if (!mkdtemp(dir)) {
            perror("mkdtemp");
            abort();
        }
    }
    return dir;
}
