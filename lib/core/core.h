/* core.h - internal glue shared by every subsystem: error reporting, allocation, refcounts. */
#ifndef KDRT_CORE_H
#define KDRT_CORE_H

#include "kdrt.h"

#include <stdarg.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#if defined(__GNUC__)
#  define KDRT__PRINTF(f, a) __attribute__((format(printf, f, a)))
#  define KDRT__LIKELY(x) __builtin_expect(!!(x), 1)
#  define KDRT__UNLIKELY(x) __builtin_expect(!!(x), 0)
#else
#  define KDRT__PRINTF(f, a)
#  define KDRT__LIKELY(x) (x)
#  define KDRT__UNLIKELY(x) (x)
#endif

/* Record a detail message for kdrt_last_error() on this thread and return status, so that
 * failures read `return kdrt__fail(KDRT_ERR_PARSE, "%s:%lu: bad index", path, line);`. */
kdrt_status kdrt__fail(kdrt_status status, const char *fmt, ...) KDRT__PRINTF(2, 3);
kdrt_status kdrt__failv(kdrt_status status, const char *fmt, va_list ap);
/* Clear the thread's detail message (called on entry of public functions that succeed). */
void kdrt__clear_error(void);

/* Overflow-checked allocation: NULL when count*size overflows or memory runs out. */
void *kdrt__malloc_array(size_t count, size_t size);
void *kdrt__calloc_array(size_t count, size_t size);
void *kdrt__realloc_array(void *p, size_t count, size_t size);
/* 64-byte aligned allocation (free with kdrt__aligned_free). */
void *kdrt__aligned_alloc(size_t bytes);
void kdrt__aligned_free(void *p);

/* Growable array of fixed-size items; capacity doubles. Returns false on overflow / OOM. */
bool kdrt__grow(void **items, size_t *capacity, size_t needed, size_t item_size);

/* Atomic reference counts. */
typedef struct kdrt__refcount { int32_t count; } kdrt__refcount;
static inline void kdrt__ref_init(kdrt__refcount *r) { r->count = 1; }
static inline void kdrt__ref_inc(kdrt__refcount *r) { __atomic_add_fetch(&r->count, 1, __ATOMIC_RELAXED); }
/* true when this was the last reference */
static inline bool kdrt__ref_dec(kdrt__refcount *r) { return __atomic_sub_fetch(&r->count, 1, __ATOMIC_ACQ_REL) == 0; }

/* Number of worker threads to use for a request: 0 means all cores. */
int kdrt__resolve_threads(int32_t requested);

/* Monotonic time in seconds. */
double kdrt__now(void);

#endif
