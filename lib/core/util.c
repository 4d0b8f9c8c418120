/* util.c - allocation helpers, thread counts, clocks. */
#define _POSIX_C_SOURCE 200809L
#define _DEFAULT_SOURCE /* madvise, MADV_HUGEPAGE (Linux) */
#include "core/core.h"

#include <stdlib.h>
#include <sys/mman.h>
#include <time.h>
#include <unistd.h>

void *kdrt__malloc_array(size_t count, size_t size)
{
    if (size != 0 && count > SIZE_MAX / size) return NULL;
    size_t bytes = count * size;
    return malloc(bytes ? bytes : 1);
}

void *kdrt__calloc_array(size_t count, size_t size)
{
    if (count == 0 || size == 0) return calloc(1, 1);
    return calloc(count, size);
}

void *kdrt__realloc_array(void *p, size_t count, size_t size)
{
    if (size != 0 && count > SIZE_MAX / size) return NULL;
    size_t bytes = count * size;
    return realloc(p, bytes ? bytes : 1);
}

#define HUGE_ALIGN ((size_t)2 << 20)
#define HUGE_MIN ((size_t)4 << 20)

void *kdrt__aligned_alloc(size_t bytes)
{
    void *p = NULL;
    if (bytes >= HUGE_MIN) {
        /* Large arrays (the tree's nodes, leaf lists and triangle records) on 2 MiB boundaries,
         * and asked to be backed by transparent huge pages: rays reach them at random, and with
         * 4 KiB pages a 100 MB tree misses the TLB on most steps. Measured on dragon-1600k
         * (a driver that builds the tree and traces 512^2 / 256^2 primary rays, 3 alternating
         * runs each): 2.77 -> 2.84 and 1.85 -> 1.91 Mrays/s, +2-3%, with 98 MB of the process in
         * AnonHugePages. Where THP is off the advice is ignored. Trees mapped from .kdtree
         * files are page-cache pages and do not get this. */
        if (posix_memalign(&p, HUGE_ALIGN, bytes) != 0) return NULL;
#if defined(MADV_HUGEPAGE)
        (void)madvise(p, (bytes + HUGE_ALIGN - 1) / HUGE_ALIGN * HUGE_ALIGN, MADV_HUGEPAGE);
#endif
        return p;
    }
    if (posix_memalign(&p, 64, bytes ? bytes : 64) != 0) return NULL;
    return p;
}

void kdrt__aligned_free(void *p) { free(p); }

bool kdrt__grow(void **items, size_t *capacity, size_t needed, size_t item_size)
{
    if (needed <= *capacity) return true;
    size_t cap = *capacity ? *capacity : 16;
    while (cap < needed) {
        if (cap > SIZE_MAX / 2) return false;
        cap *= 2;
    }
    void *p = kdrt__realloc_array(*items, cap, item_size);
    if (!p) return false;
    *items = p;
    *capacity = cap;
    return true;
}

int kdrt__resolve_threads(int32_t requested)
{
    if (requested > 0) return requested > 1024 ? 1024 : (int)requested;
    long n = sysconf(_SC_NPROCESSORS_ONLN);
    return n > 0 ? (int)n : 1;
}

double kdrt__now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}
