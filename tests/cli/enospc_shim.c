/* enospc_shim.c - LD_PRELOAD shim for the disk-full test of kdbuild: once more than
 * $KDRT_TEST_ENOSPC_AFTER bytes have been written to files (descriptors above 2), write() fails
 * with ENOSPC, as on a full file system. Without the variable it passes everything through. */
#ifndef _GNU_SOURCE
#define _GNU_SOURCE
#endif
#include <dlfcn.h>
#include <errno.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>
#include <unistd.h>

ssize_t write(int fd, const void *buf, size_t count)
{
    static ssize_t (*real_write)(int, const void *, size_t);
    static long long written;
    if (!real_write) {
        void *sym = dlsym(RTLD_NEXT, "write"); /* memcpy: ISO C has no object-to-function cast */
        memcpy(&real_write, &sym, sizeof sym);
    }
    const char *limit = getenv("KDRT_TEST_ENOSPC_AFTER");
    if (limit && fd > 2) {
        long long max = atoll(limit);
        if (written >= max) {
            errno = ENOSPC;
            return -1;
        }
        if (written + (long long)count > max) count = (size_t)(max - written); /* a short write first */
        ssize_t w = real_write(fd, buf, count);
        if (w > 0) written += w;
        return w;
    }
    return real_write(fd, buf, count);
}
