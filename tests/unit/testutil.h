/* testutil.h - helpers shared by the unit tests. */
#ifndef KDRT_TESTUTIL_H
#define KDRT_TESTUTIL_H

#include <stddef.h>

/* Path of a file under the shared scenes folder ($KDRT_SCENES, else ../shared/scenes relative to
 * $KDRT_SOURCE_ROOT), written into buf. Returns NULL, after printing a visible "SKIP" message,
 * when the folder or file is absent, so the caller can skip(). */
const char *kdrt_test_scene_path(const char *name, char *buf, size_t size);

/* Path of a file under the source tree (e.g. "tests/golden/x.kdtree"). */
const char *kdrt_test_source_path(const char *name, char *buf, size_t size);

/* A fresh temporary directory for this test process ($TMPDIR or /tmp), removed with its contents
 * when the process exits normally; set KDRT_TEST_KEEP=1 to keep it (printed at exit). */
const char *kdrt_test_tmpdir(void);

#endif
