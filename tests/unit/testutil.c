/* testutil.c - locating shared scenes and temporary files for the unit tests. */
#include "testutil.h"

#include <ftw.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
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

static char tmp_dir[256];

static int remove_entry(const char *path, const struct stat *st, int flag, struct FTW *ftw)
{
    (void)st;
    (void)flag;
    (void)ftw;
    if (remove(path) != 0) perror(path);
    return 0;
}

/* At exit: the directory and everything the tests left in it, unless KDRT_TEST_KEEP is set to
 * something other than 0 (then its path is printed, for a look at what a failing test wrote). */
static void remove_tmpdir(void)
{
    const char *keep = getenv("KDRT_TEST_KEEP");
    if (keep && *keep && strcmp(keep, "0") != 0) {
        fprintf(stderr, "KDRT_TEST_KEEP: test files kept in %s\n", tmp_dir);
        return;
    }
    nftw(tmp_dir, remove_entry, 16, FTW_DEPTH | FTW_PHYS);
}

const char *kdrt_test_tmpdir(void)
{
    if (!tmp_dir[0]) {
        const char *base = getenv("TMPDIR");
        snprintf(tmp_dir, sizeof tmp_dir, "%s/kdrt-test-XXXXXX", base && *base ? base : "/tmp");
        if (!mkdtemp(tmp_dir)) {
            perror("mkdtemp");
            abort();
        }
        atexit(remove_tmpdir);
    }
    return tmp_dir;
}
