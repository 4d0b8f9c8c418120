/* util.c - allocation helpers, thread counts, clocks. */
#define _POSIX_C_SOURCE 200809L
#include "core/core.h"

#include <stdlib.h>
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

void *kdrt__aligned_alloc(size_t bytes)
{
    void *p = NULL;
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
