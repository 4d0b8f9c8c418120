/* progressive.c - the rows of a progressive frame: tracing a grid level into the canvas and the
 * cost buffer, interpolating the full image from it, the adaptive supersampling pass, and the
 * planning of each phase's pieces (see progressive.h for the grid). Pixels are shaded only by
 * the renderer's own per-pixel functions (kdrt__sample_pixel, kdrt__trace_camera,
 * kdrt__sample_adaptive), so a finished frame is bit-identical to kdrt_render(). */
#include "render/progressive.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static bool on_grid(uint32_t v, uint32_t n, uint32_t s)
{
    return v % s == 0 || v == n - 1;
}

kdrt_status kdrt__prog_frame_reset(kdrt__prog_frame *f, uint32_t w, uint32_t h, uint32_t pieces,
                                   bool adaptive)
{
    size_t n = (size_t)w * h;
    if (n > f->capacity || !f->canvas) {
        free(f->canvas); free(f->image); free(f->cost); free(f->traced);
        f->canvas = kdrt__malloc_array(n, 3 * sizeof(float));
        f->image = kdrt__malloc_array(n, 6 * sizeof(float));   /* two images, see image_of */
        f->cost = kdrt__malloc_array(n, sizeof(float));
        f->traced = kdrt__malloc_array(n, 1);
        f->capacity = f->canvas && f->image && f->cost && f->traced ? n : 0;
        if (!f->capacity)
            return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory for a %ux%u job frame", w, h);
    }
    /* Per-row, per-column and per-item buffers: kept while the frame's shape is unchanged, so a
     * restart (a camera move) allocates nothing; the item arrays are over the mmap threshold
     * at 512 x 512, and fresh mappings would be paid for in page faults on the restart's
     * critical path. */
    if (f->row_cost && f->w == w && f->h == h && f->piece_capacity == pieces) {
        memset(f->row_cost, 0, ((size_t)h + 1) * sizeof *f->row_cost);
        memset(f->row_traced, 0, ((size_t)h + 1) * sizeof *f->row_traced);
        goto sized;
    }
    free(f->row_cost); free(f->row_traced); free(f->rows); free(f->rows2); free(f->pred);
    free(f->xa); free(f->xb); free(f->item_cost); free(f->item_n);
    free(f->ix0); free(f->ix1); free(f->fx); free(f->piece_start); free(f->scratch);
    f->row_cost = kdrt__calloc_array((size_t)h + 1, sizeof *f->row_cost);
    f->row_traced = kdrt__calloc_array((size_t)h + 1, sizeof *f->row_traced);
    /* Work items: at most one per (row, tile column), or one per row or corner row. */
    size_t items = ((size_t)h + 1) * ((w + KDRT__TILE - 1) / KDRT__TILE + 1);
    f->rows = kdrt__malloc_array(items, sizeof *f->rows);
    f->rows2 = kdrt__malloc_array(items, sizeof *f->rows2);
    f->pred = kdrt__malloc_array(items, sizeof *f->pred);
    f->xa = kdrt__malloc_array(items, sizeof *f->xa);
    f->xb = kdrt__malloc_array(items, sizeof *f->xb);
    f->item_cost = kdrt__malloc_array(items, 2 * sizeof *f->item_cost);
    f->item_n = kdrt__malloc_array(items, 2 * sizeof *f->item_n);
    f->ix0 = kdrt__malloc_array(w, sizeof *f->ix0);
    f->ix1 = kdrt__malloc_array(w, sizeof *f->ix1);
    f->fx = kdrt__malloc_array(w, sizeof *f->fx);
    f->piece_start = kdrt__malloc_array((size_t)pieces + 1, sizeof *f->piece_start);
    f->scratch = kdrt__malloc_array((size_t)pieces * w, 6 * sizeof *f->scratch);
    f->piece_capacity = pieces;
    if (!f->row_cost || !f->row_traced || !f->rows || !f->rows2 || !f->pred || !f->ix0 || !f->ix1 || !f->fx ||
        !f->piece_start || !f->scratch || !f->xa || !f->xb || !f->item_cost || !f->item_n) {
        f->piece_capacity = 0;   /* never reuse a partly allocated set */
        return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory for a %ux%u job frame", w, h);
    }
sized:
    if (adaptive) {
        size_t nc = ((size_t)w + 1) * ((size_t)h + 1);
        if (nc > f->aa_capacity || !f->corners) {
            free(f->corners);
            free(f->aa);
            f->corners = kdrt__malloc_array(nc, 3 * sizeof(float));
            f->aa = kdrt__malloc_array(nc, 3 * sizeof(float));   /* nc >= n */
            f->aa_capacity = f->corners && f->aa ? nc : 0;
            if (!f->aa_capacity)
                return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory for %ux%u AA buffers", w, h);
        }
    }
    f->w = w;
    f->h = h;
    memset(f->traced, 0, n);
    f->row_n = 0;
    f->piece_n = 0;
    return KDRT_OK;
}

void kdrt__prog_frame_free(kdrt__prog_frame *f)
{
    free(f->canvas); free(f->image); free(f->cost); free(f->traced);
    free(f->row_cost); free(f->row_traced); free(f->corners); free(f->aa);
    free(f->rows); free(f->rows2); free(f->pred); free(f->piece_start);
    free(f->xa); free(f->xb); free(f->item_cost); free(f->item_n);
    free(f->ix0); free(f->ix1); free(f->fx); free(f->scratch);
    memset(f, 0, sizeof *f);
}

uint32_t kdrt__prog_phases(uint32_t s0, bool adaptive, bool interp, kdrt__phase *out)
{
    uint32_t n = 0;
    for (uint32_t s = s0; s >= 1; s /= 2) {
        kdrt__phase t = {KDRT__PHASE_TRACE, s, s == s0};
        out[n++] = t;
        if (s > 1 && interp) {
            kdrt__phase i = {KDRT__PHASE_INTERP, s, false};
            out[n++] = i;
        }
    }
    if (adaptive) {
        kdrt__phase c = {KDRT__PHASE_CORNERS, 0, false}, a = {KDRT__PHASE_ADAPTIVE, 0, false};
        out[n++] = c;
        out[n++] = a;
    }
    return n;
}

/* Values v in [0, n) with v = r (mod m), r < m. */
static uint32_t residues_below(uint32_t n, uint32_t r, uint32_t m)
{
    return n > r ? (n - r - 1) / m + 1 : 0;
}

/* New pixels of row y at level s among the columns [xa, xb), and whether the row already holds
 * traced pixels (it is a row of the previous, twice as coarse level): then they are the odd
 * multiples of s except w - 1, which every level already has; otherwise the multiples of s and
 * w - 1. */
static uint32_t new_in_segment(uint32_t w, uint32_t h, uint32_t s, bool first, uint32_t y,
                               uint32_t xa, uint32_t xb, bool *old_row)
{
    *old_row = !first && on_grid(y, h, 2 * s);
    if (*old_row) {
        uint32_t end = xb < w - 1 ? xb : w - 1;
        return end > xa ? residues_below(end, s, 2 * s) - residues_below(xa, s, 2 * s) : 0;
    }
    uint32_t n = residues_below(xb, 0, s) - residues_below(xa, 0, s);
    return n + ((w - 1) % s != 0 && xa <= w - 1 && w - 1 < xb);
}

/* Mean traced cost per pixel of row y (0 when none traced). */
static double row_mean(const kdrt__prog_frame *f, uint32_t y)
{
    return f->row_traced[y] ? f->row_cost[y] / f->row_traced[y] : 0.0;
}

/* Predicted seconds per new pixel of grid row y at level p (1 for the first level): the cost
 * buffer interpolated linearly between the two bracketing rows of the previous level (bilinear
 * interpolation of the cost buffer, summed along the row, is this linear interpolation of the
 * row means up to the row's end points). */
static double predicted_per_pixel(const kdrt__prog_frame *f, const kdrt__phase *p, uint32_t y,
                                  bool old_row)
{
    if (p->first) return 1.0;
    uint32_t h = f->h, s2 = 2 * p->spacing;
    uint32_t y0 = y / s2 * s2;
    uint32_t y1 = y0 + s2 < h - 1 ? y0 + s2 : h - 1;
    if (old_row || y1 == y0) return row_mean(f, old_row ? y : y0);
    double t = (double)(y - y0) / (double)(y1 - y0);
    return (1.0 - t) * row_mean(f, y0) + t * row_mean(f, y1);
}

static void split(kdrt__prog_frame *f, uint32_t pieces)
{
    double total = 0.0;
    for (uint32_t i = 0; i < f->row_n; i++) total += f->pred[i];
    if (pieces < 1) pieces = 1;
    if (pieces > f->piece_capacity) pieces = f->piece_capacity;
    f->piece_n = pieces;
    f->predicted_total = total;
    /* Piece k ends where the running predicted time first reaches (k+1)/pieces of the total
     * (the design's MakeThreads, thesis fig. 27, but on whole rows of the level's own list, so a
     * piece never starts off the grid: the cause of its appendix E holes is not possible here). */
    uint32_t k = 0, i = 0;
    double run = 0.0;
    f->piece_start[0] = 0;
    for (k = 1; k < pieces; k++) {
        double target = total * (double)k / (double)pieces;
        while (i < f->row_n && run + 0.5 * f->pred[i] < target) run += f->pred[i++];
        f->piece_start[k] = i;
    }
    f->piece_start[pieces] = f->row_n;
}

/* Per column x of level s: the neighbouring grid columns x0 <= x <= x1 and fx = (x - x0) /
 * (x1 - x0), with x0 = x1 and fx = 0 exactly when x is a grid column. */
static void columns(uint32_t w, uint32_t s, uint32_t *ix0, uint32_t *ix1, float *fx)
{
    for (uint32_t x = 0; x < w; x++) {
        uint32_t x0 = x / s * s;
        uint32_t x1 = x0 + s < w - 1 ? x0 + s : w - 1;
        if (x == x0 || x == w - 1) x0 = x1 = x;
        ix0[x] = x0;
        ix1[x] = x1;
        fx[x] = x1 > x0 ? (float)(x - x0) / (float)(x1 - x0) : 0.0f;
    }
}

void kdrt__prog_plan(kdrt__prog_frame *f, const kdrt__phase *p, uint32_t pieces)
{
    uint32_t w = f->w, h = f->h;
    f->row_n = 0;
    switch (p->kind) {
    case KDRT__PHASE_TRACE: {
        uint32_t s = p->spacing;
        /* Items in tile order: bands of KDRT__TILE image rows, in each band the tile columns
         * left to right, in each tile column the band's grid rows. Rays of one piece thus stay
         * in a compact image region, as in kdrt_render()'s tiles, instead of sweeping whole rows
         * (on bunny and dragon-1600k whole-row order made the final level's kd-tree walks
         * measurably slower than the one-shot render's; see bench_progressive).
         * A row of the previous level (old: its new pixels are every other grid column) and the
         * new row below it form one item, a strip traced column by column (trace_item), so that
         * a packet of four rays covers a compact 3 x 2 cell block like kdrt_render()'s 2 x 2
         * pixel blocks, not four cells of one row. */
        for (uint32_t band = 0; band < h; band += KDRT__TILE) {
            uint32_t band_end = band + KDRT__TILE < h ? band + KDRT__TILE : h;
            for (uint32_t xa = 0; xa < w; xa += KDRT__TILE) {
                uint32_t xb = xa + KDRT__TILE < w ? xa + KDRT__TILE : w;
                for (uint32_t y = band; y < band_end; y++) {
                    if (!on_grid(y, h, s)) continue;
                    bool old_row;
                    uint32_t n = new_in_segment(w, h, s, p->first, y, xa, xb, &old_row);
                    if (n == 0) continue;
                    uint32_t i = f->row_n++;
                    f->rows[i] = y;
                    f->rows2[i] = KDRT__NO_ROW;
                    f->xa[i] = xa;
                    f->xb[i] = xb;
                    f->item_cost[2 * i] = f->item_cost[2 * i + 1] = 0.0;
                    f->item_n[2 * i] = f->item_n[2 * i + 1] = 0;
                    f->pred[i] = predicted_per_pixel(f, p, y, old_row) * n;
                    uint32_t y1 = y + s;
                    bool old1;
                    if (old_row && y1 < band_end && on_grid(y1, h, s)) {
                        uint32_t n1 = new_in_segment(w, h, s, p->first, y1, xa, xb, &old1);
                        if (!old1 && n1) {
                            f->rows2[i] = y1;
                            f->pred[i] += predicted_per_pixel(f, p, y1, false) * n1;
                            y = y1;   /* taken */
                        }
                    }
                }
            }
        }
        break;
    }
    case KDRT__PHASE_INTERP: {
        /* One work item per band of rows [y0, y0 + s) between two grid rows (see interp_band). */
        uint32_t s = p->spacing;
        columns(w, s, f->ix0, f->ix1, f->fx);
        for (uint32_t y = 0; y < h; y += s) {
            f->rows[f->row_n] = y;
            f->pred[f->row_n++] = (double)(y + s < h ? s : h - y);
        }
        break;
    }
    case KDRT__PHASE_CORNERS:
    case KDRT__PHASE_ADAPTIVE: {
        /* A corner row costs about what the pixel row below it cost (one ray each); the
         * adaptive pass is predicted by the same row costs (edges are where it splits). */
        uint32_t rows = p->kind == KDRT__PHASE_CORNERS ? h + 1 : h;
        for (uint32_t y = 0; y < rows; y++) {
            f->rows[f->row_n] = y;
            f->pred[f->row_n++] = f->row_cost[y < h ? y : h - 1] + 1e-9;
        }
        break;
    }
    }
    split(f, pieces);
}

static bool cancelled(const int32_t *cancel)
{
    return __atomic_load_n(cancel, __ATOMIC_RELAXED) != 0;
}

/* Pixels timed together: one clock read per group instead of per pixel. A clock_gettime costs
 * about 23 ns here (vDSO, tsc clock source), a showcase pixel about 150 ns, so timing every
 * pixel alone was a 10-15 % overhead on the frame; per group of 8 it was under 2 %. Each pixel
 * of a group gets the group's mean cost: the cost buffer is then exact per row and per group,
 * which is all the planner uses (it sums rows). The cancel flag is read once per group too, so a
 * cancelled level stops within 16 pixels. With one ray per pixel a group is traced as one
 * packet of sixteen rays; with n x n samples each pixel's samples go in packets of four. */
#define GROUP 16u

/* Shade the pixels (x[i], y[i]), i < n <= GROUP, into the canvas as packets (one ray per pixel:
 * one packet of up to sixteen camera rays; n x n samples: kdrt__sample_pixels4 per four pixels);
 * the same colours as one at a time. */
static void trace_packet(const kdrt__render_ctx *ctx, kdrt__prog_frame *f, const uint32_t *x,
                         const uint32_t *y, uint32_t n, kdrt__counters *counters)
{
    float rgb[3 * GROUP];
    const kdrt_render_options *o = &ctx->opt;
    /* The adaptive mode's levels preview with one centre ray (its own pass comes last); the
     * other modes shade each pixel exactly as kdrt_render() does. */
    if (o->aa_mode == KDRT_AA_ADAPTIVE || o->aa_mode == KDRT_AA_OFF || o->aa_grid <= 1) {
        float cx[16], cy[16];
        for (uint32_t i = 0; i < 16; i++) {
            cx[i] = (float)x[i < n ? i : 0] + 0.5f;
            cy[i] = (float)y[i < n ? i : 0] + 0.5f;
        }
        counters->primary += n;
        kdrt__trace_camera16(ctx, cx, cy, (int)((1u << n) - 1u), rgb, counters);
    } else {
        for (uint32_t k = 0; k < n; k += 4) {
            uint32_t px[4], py[4], m = n - k < 4 ? n - k : 4;
            for (uint32_t i = 0; i < 4; i++) {
                px[i] = x[k + (i < m ? i : 0)];
                py[i] = y[k + (i < m ? i : 0)];
            }
            kdrt__sample_pixels4(ctx, px, py, (int)((1u << m) - 1u), rgb + 3 * k, counters);
        }
    }
    for (uint32_t i = 0; i < n; i++) {
        size_t k = (size_t)y[i] * f->w + x[i];
        memcpy(f->canvas + 3 * k, rgb + 3 * i, 3 * sizeof(float));
        f->traced[k]++;
    }
}

/* Whether row y of level s traces column x, x in X_s: an old row (one of the previous level)
 * the odd multiples of s except w - 1, a new row all of X_s. */
static inline bool row_needs(bool old_row, uint32_t x, uint32_t w, uint32_t s)
{
    return !old_row || (x % (2 * s) == s && x != w - 1);
}

/* The pixels of a trace item in order: the columns of X_s in [xa, xb) left to right, in each
 * the item's rows top to bottom. */
typedef struct item_walk {
    uint32_t w, s, xb, x, r, nrows, ys[2];
    bool old[2], last_col;
} item_walk;

static bool item_next(item_walk *it, uint32_t *x, uint32_t *row)
{
    for (;;) {
        if (it->x >= it->xb) {
            if (!it->last_col) return false;
            it->x = it->w - 1;   /* the extra last column; the next step leaves the segment */
            it->last_col = false;
        }
        while (it->r < it->nrows) {
            uint32_t r = it->r++;
            if (row_needs(it->old[r], it->x, it->w, it->s)) {
                *x = it->x;
                *row = r;
                return true;
            }
        }
        it->r = 0;
        it->x += it->s;
    }
}

static bool trace_item(const kdrt__render_ctx *ctx, kdrt__prog_frame *f, const kdrt__phase *p,
                       uint32_t item, const int32_t *cancel, kdrt__counters *counters)
{
    uint32_t w = f->w, s = p->spacing, xa = f->xa[item];
    item_walk it;
    memset(&it, 0, sizeof it);
    it.w = w;
    it.s = s;
    it.xb = f->xb[item];
    it.x = (xa + s - 1) / s * s;
    it.ys[0] = f->rows[item];
    it.ys[1] = f->rows2[item];
    it.nrows = it.ys[1] == KDRT__NO_ROW ? 1 : 2;
    for (uint32_t r = 0; r < it.nrows; r++) it.old[r] = !p->first && on_grid(it.ys[r], f->h, 2 * s);
    /* X_s holds w - 1: the extra last column, when it is in this segment */
    it.last_col = (w - 1) % s != 0 && xa <= w - 1 && w - 1 < it.xb;
    double row_time[2] = {0.0, 0.0}, t = kdrt__now();
    uint32_t row_n[2] = {0, 0};
    /* Pixels are taken in groups of GROUP, traced as one packet and timed together. */
    for (;;) {
        uint32_t gx[GROUP], gy[GROUP], gr[GROUP], g = 0;
        while (g < GROUP && item_next(&it, &gx[g], &gr[g])) {
            gy[g] = it.ys[gr[g]];
            g++;
        }
        if (g == 0) break;
        if (cancelled(cancel)) return false;
        trace_packet(ctx, f, gx, gy, g, counters);
        double t1 = kdrt__now();
        float per = (float)((t1 - t) / g);
        for (uint32_t k = 0; k < g; k++) {
            f->cost[(size_t)gy[k] * w + gx[k]] = per;
            row_time[gr[k]] += per;
            row_n[gr[k]]++;
        }
        t = t1;
    }
    /* Several items (threads) share a row: the row sums are made in kdrt__prog_fold. */
    for (uint32_t r = 0; r < 2; r++) {
        f->item_cost[2 * item + r] = row_time[r];
        f->item_n[2 * item + r] = row_n[r];
    }
    return true;
}

void kdrt__prog_fold(kdrt__prog_frame *f, const kdrt__phase *p)
{
    if (p->kind != KDRT__PHASE_TRACE) return;
    for (uint32_t i = 0; i < f->row_n; i++) {
        f->row_cost[f->rows[i]] += f->item_cost[2 * i];
        f->row_traced[f->rows[i]] += f->item_n[2 * i];
        if (f->rows2[i] != KDRT__NO_ROW) {
            f->row_cost[f->rows2[i]] += f->item_cost[2 * i + 1];
            f->row_traced[f->rows2[i]] += f->item_n[2 * i + 1];
        }
    }
}

/* The original design's weights (thesis eq. 2.4.7-2.4.9): wx = 1 - fx, wy = 1 - fy, each
 * corner's weight is the Euclidean length of its two linear weights,
 *     W_tl = sqrt(wx^2 + wy^2),        W_tr = sqrt((1-wx)^2 + wy^2),
 *     W_bl = sqrt(wx^2 + (1-wy)^2),    W_br = sqrt((1-wx)^2 + (1-wy)^2),
 * normalised to sum 1. They are largest at the nearest corner and 0 at the opposite one, but do
 * not reproduce a corner at that corner (there W_tl = sqrt 2 / (2 + sqrt 2) = 0.41), so traced
 * pixels keep their traced value and their neighbours jump. Kept for the benchmark's comparison;
 * the default is the bilinear product below. */
static void thesis_weights(float fx, float fy, float w[4])
{
    float wx = 1.0f - fx, wy = 1.0f - fy;
    w[0] = sqrtf(wx * wx + wy * wy);
    w[1] = sqrtf(fx * fx + wy * wy);
    w[2] = sqrtf(wx * wx + fy * fy);
    w[3] = sqrtf(fx * fx + fy * fy);
    float inv = 1.0f / (w[0] + w[1] + w[2] + w[3]);
    for (int k = 0; k < 4; k++) w[k] *= inv;
}

/* Successive levels interpolate into alternate halves of f->image, so the image reported for
 * one level stays intact while the next level is interpolated (a cancelled frame's last
 * reported image is still whole for kdrt_job_copy_image). */
static float *image_of(const kdrt__prog_frame *f, uint32_t spacing)
{
    return f->image + ((uint32_t)__builtin_ctz(spacing) & 1u) * 3 * (size_t)f->w * f->h;
}

/* The thesis weights are not separable: each pixel is evaluated from its four corners. */
static void interp_row_thesis(const float *canvas, uint32_t w, uint32_t h, uint32_t s, uint32_t y,
                              const uint32_t *ix0, const uint32_t *ix1, const float *fxs, float *out)
{
    uint32_t y0 = y / s * s, y1 = y0 + s < h - 1 ? y0 + s : h - 1;
    if (y == y0 || y == h - 1) y0 = y1 = y;
    float fy = y1 > y0 ? (float)(y - y0) / (float)(y1 - y0) : 0.0f;
    const float *r0 = canvas + 3 * (size_t)y0 * w, *r1 = canvas + 3 * (size_t)y1 * w;
    for (uint32_t x = 0; x < w; x++) {
        const float *a = r0 + 3 * ix0[x], *b = r0 + 3 * ix1[x];
        const float *c = r1 + 3 * ix0[x], *d = r1 + 3 * ix1[x];
        float fx = fxs[x];
        float *o = out + 3 * x;
        if (fx == 0.0f && fy == 0.0f) {
            o[0] = a[0]; o[1] = a[1]; o[2] = a[2];   /* a traced pixel */
        } else {
            float wt[4];
            thesis_weights(fx, fy, wt);
            for (int k = 0; k < 3; k++) o[k] = wt[0] * a[k] + wt[1] * b[k] + wt[2] * c[k] + wt[3] * d[k];
        }
    }
}

/* o = top + fy (bottom - top) over n floats; restrict so that the compiler vectorises it. */
static void lerp_rows(float *restrict o, const float *restrict top, const float *restrict bottom,
                      float fy, size_t n)
{
    for (size_t k = 0; k < n; k++) o[k] = top[k] + fy * (bottom[k] - top[k]);
}

/* A grid row interpolated along x: traced pixels copied, the others a + fx (b - a). */
static void interp_x(const float *src, uint32_t w, const uint32_t *ix0, const uint32_t *ix1,
                     const float *fxs, float *dst)
{
    for (uint32_t x = 0; x < w; x++) {
        const float *a = src + 3 * ix0[x], *b = src + 3 * ix1[x];
        float fx = fxs[x];
        float *o = dst + 3 * x;
        if (fx == 0.0f) {
            o[0] = a[0]; o[1] = a[1]; o[2] = a[2];
        } else {
            for (int k = 0; k < 3; k++) o[k] = a[k] + fx * (b[k] - a[k]);
        }
    }
}

/* Interpolate the rows [y0, y0 + s) of the image (y0 a multiple of s) into out (the whole
 * image). Bilinear: weights (1-fx)(1-fy), fx(1-fy), (1-fx)fy, fx fy on the four surrounding
 * traced pixels, evaluated as a lerp along x on the two bounding grid rows and one along y
 * between them. Separating it this way does the x lerps once per band instead of once per row
 * (per pixel about one multiply-add per channel, vectorisable), with the same floating-point
 * expressions as before: top = a + fx (b - a), out = top + fy (bottom - top). Exact at traced
 * pixels and continuous across cells, so refining never makes a pixel jump. scratch holds 6 w
 * floats. */
static void interp_band(const float *canvas, uint32_t w, uint32_t h, uint32_t s, uint32_t y0,
                        bool thesis, const uint32_t *ix0, const uint32_t *ix1, const float *fx,
                        float *scratch, float *out)
{
    uint32_t y1 = y0 + s < h - 1 ? y0 + s : h - 1;
    uint32_t yend = y0 + s < h ? y0 + s : h;
    if (thesis) {
        for (uint32_t y = y0; y < yend; y++)
            interp_row_thesis(canvas, w, h, s, y, ix0, ix1, fx, out + 3 * (size_t)y * w);
        return;
    }
    size_t rw = 3 * (size_t)w;
    float *top = scratch, *bottom = scratch + rw;
    interp_x(canvas + (size_t)y0 * rw, w, ix0, ix1, fx, top);
    if (y1 > y0) interp_x(canvas + (size_t)y1 * rw, w, ix0, ix1, fx, bottom);
    for (uint32_t y = y0; y < yend; y++) {
        float *o = out + (size_t)y * rw;
        if (y == y0) {
            memcpy(o, top, rw * sizeof(float));
        } else if (y == y1) {
            memcpy(o, bottom, rw * sizeof(float));   /* the last image row, traced */
        } else {
            lerp_rows(o, top, bottom, (float)(y - y0) / (float)(y1 - y0), rw);
        }
    }
}

kdrt_status kdrt__prog_interp_image(const kdrt__prog_frame *f, uint32_t s, float *out)
{
    uint32_t w = f->w, h = f->h;
    uint32_t *ix = kdrt__malloc_array((size_t)w, 2 * sizeof *ix);
    float *fx = kdrt__malloc_array((size_t)w, 7 * sizeof *fx);   /* fx and the scratch rows */
    if (!ix || !fx) {
        free(ix);
        free(fx);
        return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory interpolating a %ux%u image", w, h);
    }
    columns(w, s, ix, ix + w, fx);
    for (uint32_t y0 = 0; y0 < h; y0 += s)
        interp_band(f->canvas, w, h, s, y0, f->interpolation == KDRT_INTERP_THESIS, ix, ix + w, fx,
                    fx + w, out);
    free(ix);
    free(fx);
    return KDRT_OK;
}

bool kdrt__prog_row(const kdrt__render_ctx *ctx, kdrt__prog_frame *f, const kdrt__phase *p,
                    uint32_t item, const int32_t *cancel, float *scratch, kdrt__counters *counters)
{
    uint32_t w = f->w, y = f->rows[item];
    switch (p->kind) {
    case KDRT__PHASE_TRACE: return trace_item(ctx, f, p, item, cancel, counters);
    case KDRT__PHASE_INTERP:
        if (cancelled(cancel)) return false;
        interp_band(f->canvas, w, f->h, p->spacing, y, f->interpolation == KDRT_INTERP_THESIS,
                    f->ix0, f->ix1, f->fx, scratch, image_of(f, p->spacing));
        return true;
    case KDRT__PHASE_CORNERS: {
        /* The same corner rays as kdrt_render()'s adaptive pass 1 (frame.c). */
        float *row = f->corners + 3 * (size_t)y * (w + 1);
        for (uint32_t x = 0; x <= w; x++) {
            if (cancelled(cancel)) return false;
            counters->primary++;
            kdrt__trace_camera(ctx, (float)x, (float)y, row + 3 * x, counters);
        }
        return true;
    }
    case KDRT__PHASE_ADAPTIVE: {
        size_t cw = (size_t)w + 1;
        const float *c = f->corners;
        for (uint32_t x = 0; x < w; x++) {
            if (cancelled(cancel)) return false;
            size_t ci = (size_t)y * cw + x;
            kdrt__sample_adaptive(ctx, x, y, c + 3 * ci, c + 3 * (ci + 1), c + 3 * (ci + cw),
                                  c + 3 * (ci + cw + 1), f->aa + 3 * ((size_t)y * w + x), counters);
        }
        return true;
    }
    }
    return true;
}

const float *kdrt__prog_view(const kdrt__prog_frame *f, const kdrt__phase *p)
{
    switch (p->kind) {
    case KDRT__PHASE_TRACE: return p->spacing == 1 ? f->canvas : NULL;
    case KDRT__PHASE_INTERP: return image_of(f, p->spacing);
    case KDRT__PHASE_ADAPTIVE: return f->aa;
    default: return NULL;
    }
}
