/* sample.c - anti-aliasing: centre sampling, uniform and jittered n x n, and the original
 * design's adaptive grid supersampling (thesis sec. 1.6.3, fig. 10-12). */
#include "render/render.h"

#include <string.h>

/* The n x n samples of pixel (px, py), n = aa_grid: sample k = j n + i sits in sub-cell (i, j),
 * at its centre (uniform) or at a jittered position whose offsets come from a hash of (seed,
 * pixel), drawn in sample order, so no sample depends on the traversal order. */
static kdrt__rng aa_rng(const kdrt_render_options *o, uint32_t px, uint32_t py)
{
    kdrt__rng rng = {kdrt__mix64(o->seed ^ 0x6a09e667f3bcc909ull ^ kdrt__mix64(((uint64_t)px << 32) | (uint64_t)py))};
    return rng;
}

static void aa_point(const kdrt_render_options *o, kdrt__rng *rng, uint32_t k, uint32_t px, uint32_t py,
                     float *sx, float *sy)
{
    uint32_t n = o->aa_grid;
    bool jitter = o->aa_mode == KDRT_AA_JITTER;
    float inv = 1.0f / (float)n;
    float ox = jitter ? kdrt__rng_float(rng) : 0.5f;
    float oy = jitter ? kdrt__rng_float(rng) : 0.5f;
    *sx = (float)px + ((float)(k % n) + ox) * inv;
    *sy = (float)py + ((float)(k / n) + oy) * inv;
}

/* The pixel's colour from the sum of its samples, and its counts. */
static void aa_finish(const kdrt_render_options *o, const float sum[3], float rgb[3], kdrt__counters *counters)
{
    uint32_t n = o->aa_grid;
    counters->primary++;
    counters->supersample += (uint64_t)n * n - 1;
    counters->pixels_supersampled++;
    kdrt__v3_scale(rgb, sum, 1.0f / (float)(n * n));
}

static bool one_sample(const kdrt_render_options *o)
{
    return o->aa_mode == KDRT_AA_OFF || o->aa_grid <= 1;
}

void kdrt__sample_pixel(const kdrt__render_ctx *ctx, uint32_t px, uint32_t py, float rgb[3],
                        kdrt__counters *counters)
{
    const kdrt_render_options *o = &ctx->opt;
    if (one_sample(o)) {
        counters->primary++;
        kdrt__trace_camera(ctx, (float)px + 0.5f, (float)py + 0.5f, rgb, counters);
        return;
    }
    kdrt__rng rng = aa_rng(o, px, py);
    float sum[3] = {0.0f, 0.0f, 0.0f}, c[3], sx, sy;
    for (uint32_t k = 0; k < o->aa_grid * o->aa_grid; k++) {
        aa_point(o, &rng, k, px, py, &sx, &sy);
        kdrt__trace_camera(ctx, sx, sy, c, counters);
        kdrt__v3_add(sum, sum, c);
    }
    aa_finish(o, sum, rgb, counters);
}

void kdrt__sample_pixels4(const kdrt__render_ctx *ctx, const uint32_t px[4], const uint32_t py[4], int lanes,
                          float *rgb, kdrt__counters *counters)
{
    const kdrt_render_options *o = &ctx->opt;
    if (one_sample(o)) {
        float x[4], y[4];
        for (int i = 0; i < 4; i++) {
            x[i] = (float)px[i] + 0.5f;
            y[i] = (float)py[i] + 0.5f;
        }
        counters->primary += kdrt__lane_count(lanes);
        kdrt__trace_camera4(ctx, x, y, lanes, rgb, counters);
        return;
    }
    /* n x n samples: each pixel's own, four at a time, summed in sample order as sample_pixel */
    uint32_t total = o->aa_grid * o->aa_grid;
    for (int i = 0; i < 4; i++) {
        if (!((lanes >> i) & 1)) continue;
        kdrt__rng rng = aa_rng(o, px[i], py[i]);
        float sum[3] = {0.0f, 0.0f, 0.0f}, sx[4], sy[4], c[12];
        for (uint32_t k = 0; k < total; k += 4) {
            uint32_t m = total - k < 4 ? total - k : 4;
            for (uint32_t l = 0; l < m; l++) aa_point(o, &rng, k + l, px[i], py[i], &sx[l], &sy[l]);
            kdrt__trace_camera4(ctx, sx, sy, (int)((1u << m) - 1u), c, counters);
            for (uint32_t l = 0; l < m; l++) kdrt__v3_add(sum, sum, c + 3 * l);
        }
        aa_finish(o, sum, rgb + 3 * i, counters);
    }
}

/* "If one of these pixel colours deviates more than 0.1 from one of the others, supersample"
 * (thesis 1.6.3): the spread max - min per channel, on colours clamped to the displayable
 * [0, 1] so that differences inside over-exposed areas (a light source) do not split. */
static bool differ(const float *c[4], float threshold)
{
    for (int k = 0; k < 3; k++) {
        float lo = 1.0f, hi = 0.0f;
        for (int i = 0; i < 4; i++) {
            float v = c[i][k];
            v = v > 0.0f ? (v < 1.0f ? v : 1.0f) : 0.0f;
            lo = fminf(lo, v);
            hi = fmaxf(hi, v);
        }
        if (hi - lo > threshold) return true;
    }
    return false;
}

/* The quad [x, x+s] x [y, y+s] with corner colours c00 (top left), c10, c01, c11. Returns the
 * mean colour over the quad: the mean of the corners when they agree or at the depth limit,
 * else the mean of the 4 sub-quads after tracing the 5 new rays of fig. 10. */
static void quad(const kdrt__render_ctx *ctx, float x, float y, float s, const float c00[3],
                 const float c10[3], const float c01[3], const float c11[3], uint32_t depth,
                 float rgb[3], kdrt__counters *counters)
{
    const float *c[4] = {c00, c10, c01, c11};
    if (depth >= ctx->opt.aa_max_depth || !differ(c, ctx->opt.aa_threshold)) {
        for (int k = 0; k < 3; k++) rgb[k] = 0.25f * (c00[k] + c10[k] + c01[k] + c11[k]);
        return;
    }
    float h = 0.5f * s;
    float c4[12], centre[3];
    const float qx[4] = {x + h, x + h, x, x + s}, qy[4] = {y, y + s, y + h, y + h};
    kdrt__trace_camera4(ctx, qx, qy, 15, c4, counters);
    const float *top = c4, *bottom = c4 + 3, *left = c4 + 6, *right = c4 + 9;
    kdrt__trace_camera(ctx, x + h, y + h, centre, counters);
    counters->supersample += 5;
    float a[3], b[3], cc[3], d[3];
    quad(ctx, x, y, h, c00, top, left, centre, depth + 1, a, counters);
    quad(ctx, x + h, y, h, top, c10, centre, right, depth + 1, b, counters);
    quad(ctx, x, y + h, h, left, centre, c01, bottom, depth + 1, cc, counters);
    quad(ctx, x + h, y + h, h, centre, right, bottom, c11, depth + 1, d, counters);
    for (int k = 0; k < 3; k++) rgb[k] = 0.25f * ((a[k] + b[k]) + (cc[k] + d[k]));
}

void kdrt__sample_adaptive(const kdrt__render_ctx *ctx, uint32_t px, uint32_t py, const float c00[3],
                           const float c10[3], const float c01[3], const float c11[3], float rgb[3],
                           kdrt__counters *counters)
{
    uint64_t before = counters->supersample;
    quad(ctx, (float)px, (float)py, 1.0f, c00, c10, c01, c11, 0, rgb, counters);
    if (counters->supersample != before) counters->pixels_supersampled++;
}
