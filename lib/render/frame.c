/* frame.c - the frame loop: OpenMP over tiles with a run-time schedule (the original design's
 * schedule(runtime), thesis sec. 2.3), per-thread tile buffers, and the adaptive pass, which
 * the original could not parallelise, split into two parallel passes over the same tiles:
 *   1. colours at the (w+1) x (h+1) pixel corners of the region,
 *   2. per pixel, supersampling decided from its own 4 corners only.
 * Every sample's value depends only on its image position and the options, so the image does
 * not depend on threads, schedule, tile size or the region rendered. Pixel centres and corners
 * are traced in 4 x 4 blocks as packets of sixteen rays (kdrt__trace_camera16), the n x n samples
 * of a supersampled pixel in packets of four; packets give every sample the colour it gets
 * alone, bit for bit. */
#include "render/render.h"

#include <omp.h>
#include <stdlib.h>
#include <string.h>

/* Per-thread counters padded to their own cache lines. */
typedef struct padded_counters {
    kdrt__counters c;
    char pad[64 - sizeof(kdrt__counters) % 64];
} padded_counters;

typedef struct tiling {
    uint32_t x0, y0, w, h;   /* the grid being tiled (pixels or corners) */
    uint32_t size, nx, ny;
} tiling;

static tiling make_tiling(uint32_t x0, uint32_t y0, uint32_t w, uint32_t h, uint32_t size)
{
    tiling t = {x0, y0, w, h, size, (w + size - 1) / size, (h + size - 1) / size};
    return t;
}

static omp_sched_t omp_kind(int32_t schedule)
{
    switch (schedule) {
    case KDRT_SCHEDULE_STATIC: return omp_sched_static;
    case KDRT_SCHEDULE_GUIDED: return omp_sched_guided;
    default: return omp_sched_dynamic;
    }
}

/* What one pass computes at grid point (gx, gy) (absolute image coordinates). */
typedef enum pass_kind { PASS_PIXELS, PASS_CORNERS, PASS_ADAPTIVE } pass_kind;

typedef struct pass {
    const kdrt__render_ctx *ctx;
    pass_kind kind;
    tiling t;
    float *out;              /* t.w * t.h * 3, row-major */
    const float *corners;    /* PASS_ADAPTIVE: (t.w+1) * (t.h+1) * 3 corner colours */
} pass;

/* The pixels (i, i+1) x (j, j+1) of a tile (those inside it), supersampled n x n, each pixel's
 * samples in packets of four (kdrt__sample_pixels4). */
static void block_run(const pass *p, uint32_t gx0, uint32_t gy0, uint32_t i, uint32_t j, uint32_t tw,
                      uint32_t th, float *buf, kdrt__counters *counters)
{
    uint32_t gx[4], gy[4];
    float rgb[12];
    int lanes = 0;
    for (uint32_t k = 0; k < 4; k++) {
        uint32_t di = k & 1u, dj = k >> 1;
        gx[k] = gx0 + i + di;
        gy[k] = gy0 + j + dj;
        if (i + di < tw && j + dj < th) lanes |= 1 << k;
    }
    kdrt__sample_pixels4(p->ctx, gx, gy, lanes, rgb, counters);
    for (uint32_t k = 0; k < 4; k++)
        if ((lanes >> k) & 1) kdrt__v3_copy(buf + 3 * ((size_t)(j + (k >> 1)) * tw + i + (k & 1u)), rgb + 3 * k);
}

/* The grid points (i .. i+3) x (j .. j+3) of a tile (those inside it) as one packet of sixteen
 * camera rays (centre samples or corners), in the lanes of kdrt__block16_lane. */
static void block16_run(const pass *p, uint32_t gx0, uint32_t gy0, uint32_t i, uint32_t j, uint32_t tw,
                        uint32_t th, float *buf, kdrt__counters *counters)
{
    const float off = p->kind == PASS_PIXELS ? 0.5f : 0.0f;   /* pixel centres or corners */
    const bool full = i + 4 <= tw && j + 4 <= th;   /* the whole block inside the tile: most blocks */
    float x[16], y[16], rgb[48];
    uint32_t di[16], dj[16];
    int lanes = full ? 0xffff : 0;
    for (uint32_t k = 0; k < 16; k++) {
        kdrt__block16_lane(k, &di[k], &dj[k]);
        x[k] = (float)(gx0 + i + di[k]) + off;
        y[k] = (float)(gy0 + j + dj[k]) + off;
        if (!full && i + di[k] < tw && j + dj[k] < th) lanes |= 1 << k;
    }
    counters->primary += kdrt__lane_count(lanes);
    kdrt__trace_camera16(p->ctx, x, y, lanes, rgb, counters);
    /* full first: then the compiler drops the per-lane test for most blocks (callgrind, bunny
     * 512^2: block16_run 6.9M instructions with the lane test alone, 5.3M with this) */
    for (uint32_t k = 0; k < 16; k++)
        if (full || (lanes >> k) & 1) kdrt__v3_copy(buf + 3 * ((size_t)(j + dj[k]) * tw + i + di[k]), rgb + 3 * k);
}

static void tile_run(const pass *p, uint32_t tile, float *buf, kdrt__counters *counters)
{
    const tiling *t = &p->t;
    uint32_t tx = tile % t->nx, ty = tile / t->nx;
    uint32_t lx = tx * t->size, ly = ty * t->size;   /* relative to the grid */
    uint32_t tw = t->w - lx < t->size ? t->w - lx : t->size;
    uint32_t th = t->h - ly < t->size ? t->h - ly : t->size;
    if (p->kind == PASS_ADAPTIVE) {
        size_t cw = (size_t)t->w + 1;
        const float *c = p->corners;
        for (uint32_t j = 0; j < th; j++)
            for (uint32_t i = 0; i < tw; i++) {
                size_t ci = (size_t)(ly + j) * cw + (lx + i);
                kdrt__sample_adaptive(p->ctx, t->x0 + lx + i, t->y0 + ly + j, c + 3 * ci, c + 3 * (ci + 1),
                                      c + 3 * (ci + cw), c + 3 * (ci + cw + 1), buf + 3 * ((size_t)j * tw + i),
                                      counters);
            }
    } else if (p->kind == PASS_CORNERS || p->ctx->opt.aa_mode == KDRT_AA_OFF || p->ctx->opt.aa_grid <= 1) {
        /* one camera ray per grid point: 4 x 4 blocks, each traced as a packet of sixteen rays */
        for (uint32_t j = 0; j < th; j += 4)
            for (uint32_t i = 0; i < tw; i += 4) block16_run(p, t->x0 + lx, t->y0 + ly, i, j, tw, th, buf, counters);
    } else {
        /* n x n samples per pixel: 2 x 2 blocks of pixels (kdrt__sample_pixels4) */
        for (uint32_t j = 0; j < th; j += 2)
            for (uint32_t i = 0; i < tw; i += 2) block_run(p, t->x0 + lx, t->y0 + ly, i, j, tw, th, buf, counters);
    }
    for (uint32_t j = 0; j < th; j++)
        memcpy(p->out + 3 * ((size_t)(ly + j) * t->w + lx), buf + 3 * (size_t)j * tw,
               3 * sizeof(float) * tw);
}

/* The progress callback's state for one kdrt__render_region call: tiles done over all its
 * passes (counted by every thread), reported by thread 0 (the calling thread) about every 1 %. */
typedef struct progress {
    kdrt_progress_fn fn;
    void *user;
    uint64_t done, total;    /* done: atomic */
    double reported;         /* thread 0 only */
    int32_t stop;            /* atomic: the callback asked to stop */
} progress;

static void progress_tile(progress *pr)
{
    uint64_t done = __atomic_add_fetch(&pr->done, 1, __ATOMIC_RELAXED);
    if (omp_get_thread_num() != 0 || done >= pr->total) return;   /* 1 is reported at the end */
    double f = (double)done / (double)pr->total;
    if (f < pr->reported + 0.01) return;
    pr->reported = f;
    if (pr->fn(pr->user, f)) __atomic_store_n(&pr->stop, 1, __ATOMIC_RELAXED);
}

static kdrt_status pass_run(const pass *p, int threads, padded_counters *pc, progress *pr)
{
    uint32_t tiles = p->t.nx * p->t.ny;
    int failed = 0;
    size_t buf_floats = 3 * (size_t)p->t.size * p->t.size;
#pragma omp parallel num_threads(threads)
    {
        float *buf = kdrt__aligned_alloc(buf_floats * sizeof(float));
        kdrt__counters *mine = &pc[omp_get_thread_num()].c;
        if (!buf) __atomic_store_n(&failed, 1, __ATOMIC_RELAXED);
        /* OpenMP 3.0 requires a signed loop variable. */
#pragma omp for schedule(runtime)
        for (int64_t i = 0; i < (int64_t)tiles; i++) {
            if (!buf || (pr->fn && __atomic_load_n(&pr->stop, __ATOMIC_RELAXED))) continue;
            tile_run(p, (uint32_t)i, buf, mine);
            if (pr->fn) progress_tile(pr);
        }
        kdrt__aligned_free(buf);
    }
    if (failed) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory for tile buffers");
    return pr->stop ? KDRT_ERR_CANCELLED : KDRT_OK;
}

kdrt_status kdrt__render_region(const kdrt__render_ctx *ctx, uint32_t x0, uint32_t y0, uint32_t w,
                                uint32_t h, float *out, kdrt__counters *counters)
{
    const kdrt_render_options *o = &ctx->opt;
    int threads = kdrt__resolve_threads(o->threads);
    padded_counters *pc = kdrt__aligned_alloc((size_t)threads * sizeof *pc);
    if (!pc) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory for counters");
    memset(pc, 0, (size_t)threads * sizeof *pc);

    /* omp_set_schedule changes the calling thread's run-sched-var; restore the caller's. */
    omp_sched_t old_kind;
    int old_chunk;
    omp_get_schedule(&old_kind, &old_chunk);
    /* chunk 0: one tile. For dynamic and guided that is OpenMP's own default; for static it
     * deals the tiles out in turn instead of in contiguous blocks, which left one thread with
     * the object's half of the frame (E(2) 0.5-0.7 on bunny, showcase, dragon-1600k). */
    omp_set_schedule(omp_kind(o->schedule), o->chunk > 0 ? (int)o->chunk : 1);

    const bool adaptive = o->aa_mode == KDRT_AA_ADAPTIVE;
    const tiling tp = make_tiling(x0, y0, w, h, o->tile_size);            /* pixels */
    const tiling tc = make_tiling(x0, y0, w + 1, h + 1, o->tile_size);    /* adaptive: corners */
    const uint64_t tiles = (uint64_t)tp.nx * tp.ny + (adaptive ? (uint64_t)tc.nx * tc.ny : 0);
    progress pr = {o->progress, o->progress_user, 0, tiles, 0.0, 0};
    kdrt_status s;
    if (adaptive) {
        float *corners = kdrt__malloc_array(((size_t)w + 1) * ((size_t)h + 1), 3 * sizeof(float));
        if (!corners) {
            s = kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory for %ux%u corner colours", w + 1, h + 1);
        } else {
            pass pc1 = {ctx, PASS_CORNERS, tc, corners, NULL};
            s = pass_run(&pc1, threads, pc, &pr);
            if (s == KDRT_OK) {
                pass pc2 = {ctx, PASS_ADAPTIVE, tp, out, corners};
                s = pass_run(&pc2, threads, pc, &pr);
            }
            free(corners);
        }
    } else {
        pass p = {ctx, PASS_PIXELS, tp, out, NULL};
        s = pass_run(&p, threads, pc, &pr);
    }
    omp_set_schedule(old_kind, old_chunk);
    if (s == KDRT_OK && pr.fn) pr.fn(pr.user, 1.0);

    memset(counters, 0, sizeof *counters);
    for (int i = 0; i < threads; i++) {
        counters->primary += pc[i].c.primary;
        counters->supersample += pc[i].c.supersample;
        counters->shadow += pc[i].c.shadow;
        counters->reflection += pc[i].c.reflection;
        counters->refraction += pc[i].c.refraction;
        counters->pixels_supersampled += pc[i].c.pixels_supersampled;
    }
    kdrt__aligned_free(pc);
    return s;
}
