/* progressive.c - the rows of a progressive frame: tracing a grid level into the canvas and the
 * cost buffer, interpolating the full image from it, the adaptive supersampling pass, and the
 * planning of each phase's pieces (see progressive.h for the grid). Pixels are shaded only by
 * the renderer's own per-pixel functions (kdrt__sample_pixel, kdrt__trace_camera,
 * kdrt__sample_adaptive), so a finished frame is bit-identical to kdrt_render(). */
#include "render/progressive.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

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
    free(f->row_cost); free(f->row_traced); free(f->rows); free(f->pred);
    free(f->xa); free(f->xb); free(f->item_cost); free(f->item_n); free(f->gx); free(f->gy); free(f->gy_pred);
    free(f->ix0); free(f->ix1); free(f->fx); free(f->piece_start); free(f->scratch);
    f->row_cost = kdrt__calloc_array((size_t)h + 1, sizeof *f->row_cost);
    f->row_traced = kdrt__calloc_array((size_t)h + 1, sizeof *f->row_traced);
    /* Work items: at most one per row or corner row (INTERP, CORNERS, ADAPTIVE), or per four grid
     * rows and KDRT__ITEM_COLS grid columns (TRACE; grids have at most w columns, h rows). */
    size_t items = ((size_t)h + 1) * ((w + KDRT__ITEM_COLS - 1) / KDRT__ITEM_COLS + 1);
    f->rows = kdrt__malloc_array(items, sizeof *f->rows);
    f->gx = kdrt__malloc_array(w, sizeof *f->gx);
    f->gy = kdrt__malloc_array(h, sizeof *f->gy);
    f->gy_pred = kdrt__malloc_array(h, sizeof *f->gy_pred);
    f->pred = kdrt__malloc_array(items, sizeof *f->pred);
    f->xa = kdrt__malloc_array(items, sizeof *f->xa);
    f->xb = kdrt__malloc_array(items, sizeof *f->xb);
    f->item_cost = kdrt__malloc_array(items, KDRT__BLOCK * sizeof *f->item_cost);
    f->item_n = kdrt__malloc_array(items, KDRT__BLOCK * sizeof *f->item_n);
    f->ix0 = kdrt__malloc_array(w, sizeof *f->ix0);
    f->ix1 = kdrt__malloc_array(w, sizeof *f->ix1);
    f->fx = kdrt__malloc_array(w, sizeof *f->fx);
    f->piece_start = kdrt__malloc_array((size_t)pieces + 1, sizeof *f->piece_start);
    f->scratch = kdrt__malloc_array((size_t)pieces * w, 6 * sizeof *f->scratch);
    f->piece_capacity = pieces;
    if (!f->row_cost || !f->row_traced || !f->rows || !f->gx || !f->gy || !f->gy_pred || !f->pred || !f->ix0 || !f->ix1 ||
        !f->fx || !f->piece_start || !f->scratch || !f->xa || !f->xb || !f->item_cost || !f->item_n) {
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
    free(f->rows); free(f->gx); free(f->gy); free(f->gy_pred); free(f->pred); free(f->piece_start);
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

/* The grid coordinates of level s along an axis of n pixels, ascending: the multiples of s and
 * n - 1 (X_s or Y_s). Returns their number. */
static uint32_t grid_list(uint32_t n, uint32_t s, uint32_t *out)
{
    uint32_t k = 0;
    for (uint32_t v = 0; v < n; v += s) out[k++] = v;
    if ((n - 1) % s != 0) out[k++] = n - 1;
    return k;
}

/* Whether grid row j of level p (row gy[j]) is a row of Y_2s, which already holds traced pixels:
 * row j of Y_s is j * s except perhaps the last, h - 1, which is on every grid, so the rows of
 * Y_2s are the even indices and the last (no division: y % 2s == 0 || y == h - 1 would be
 * the same). */
static bool old_grid_row(const kdrt__prog_frame *f, const kdrt__phase *p, uint32_t j)
{
    return !p->first && (j % 2 == 0 || j == f->gy_n - 1);
}

/* The same for grid column i (column gx[i]) and X_2s. */
static bool old_grid_col(const kdrt__prog_frame *f, const kdrt__phase *p, uint32_t i)
{
    return !p->first && (i % 2 == 0 || i == f->gx_n - 1);
}

/* New pixels of grid row j at level s among the grid columns [ca, cb): in a row of Y_2s the
 * columns off X_2s, which by the same argument are the odd indices other than the last;
 * otherwise every column. */
static uint32_t new_in_row(const kdrt__prog_frame *f, const kdrt__phase *p, uint32_t j, uint32_t ca, uint32_t cb)
{
    if (!old_grid_row(f, p, j)) return cb - ca;
    uint32_t last = f->gx_n - 1;
    return cb / 2 - ca / 2 - (ca <= last && last < cb && last % 2 == 1);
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

/* Share of the predicted time that the pieces after the first `threads` take (when there are
 * more pieces than threads), in halving sizes. */
#define TAIL_SHARE 0.25

static void split(kdrt__prog_frame *f, uint32_t pieces, uint32_t threads)
{
    double total = 0.0;
    for (uint32_t i = 0; i < f->row_n; i++) total += f->pred[i];
    if (pieces < 1) pieces = 1;
    if (pieces > f->piece_capacity) pieces = f->piece_capacity;
    if (threads < 1 || threads > pieces) threads = pieces;
    f->piece_n = pieces;
    f->predicted_total = total;
    /* Piece k ends where the running predicted time first reaches the end of its share (the
     * design's MakeThreads, thesis fig. 27, but on whole items of the level's own list, so a
     * piece never starts off the grid: the cause of its appendix E holes is not possible here).
     * With one piece per thread the shares are equal. With more, the first `threads` pieces
     * share 1 - TAIL_SHARE of the time equally and the others TAIL_SHARE in halving sizes:
     * threads take pieces in order, so one whose big piece was predicted too expensive takes
     * the small ones, and the last to finish waits for at most the smallest. Equal pieces
     * leave a prediction error of a whole piece: bunny, 2 threads, the last level's busiest /
     * mean thread CPU time was about 1.09 with two pieces and 1.03 with eight equal ones. */
    uint32_t tail = pieces - threads;
    const double r = 0.5, big = tail ? (1.0 - TAIL_SHARE) / threads : 1.0 / threads;
    const double tail_sum = tail ? (1.0 - pow(r, (double)tail)) / (1.0 - r) : 1.0;
    uint32_t i = 0;
    double run = 0.0, end = 0.0, size = TAIL_SHARE / tail_sum;
    f->piece_start[0] = 0;
    for (uint32_t k = 1; k < pieces; k++) {
        if (k <= threads) {
            end += big;
        } else {
            end += size;
            size *= r;
        }
        double target = total * end;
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

/* Append the TRACE item of grid rows r0 .. r0 + 3 and grid columns ca .. ca + 15 (those that
 * exist) to the plan, with its predicted time, unless it has no new pixels. */
static void plan_trace_item(kdrt__prog_frame *f, const kdrt__phase *p, uint32_t r0, uint32_t ca)
{
    uint32_t rn = f->gy_n - r0 < KDRT__BLOCK ? f->gy_n - r0 : KDRT__BLOCK;
    uint32_t cb = f->gx_n - ca < KDRT__ITEM_COLS ? f->gx_n : ca + KDRT__ITEM_COLS;
    double pred = 0.0;
    uint32_t n = 0;
    for (uint32_t r = 0; r < rn; r++) {
        uint32_t k = new_in_row(f, p, r0 + r, ca, cb);
        pred += f->gy_pred[r0 + r] * k;
        n += k;
    }
    if (n == 0) return;
    uint32_t i = f->row_n++;
    f->rows[i] = r0;
    f->xa[i] = ca;
    f->xb[i] = cb;
    f->pred[i] = pred;   /* item_cost and item_n: written whole by trace_item */
}

void kdrt__prog_plan(kdrt__prog_frame *f, const kdrt__phase *p, uint32_t pieces, uint32_t threads)
{
    uint32_t w = f->w, h = f->h;
    f->row_n = 0;
    switch (p->kind) {
    case KDRT__PHASE_TRACE: {
        /* Items in tile order: bands of 16 grid rows top to bottom, in each band tiles of 16 x
         * 16 grid points left to right, in each tile its four items of four grid rows top to
         * bottom (an item: 4 grid rows by KDRT__ITEM_COLS = 16 grid columns). trace_item takes an
         * item's new points sixteen at a time, quad column by quad column (item_pixels): a
         * piece (a run of items) stays in a compact image region, and its packets are compact.
         * At spacing 1 the first level's packets are kdrt_render()'s 4 x 4 blocks. Rows or
         * two-row strips as items made the job's packets span 16 x 1 or 11 x 2 pixels, and its
         * per-pixel cost 1.2 times kdrt_render()'s (bench_progressive). */
        uint32_t s = p->spacing;
        f->gx_n = grid_list(w, s, f->gx);
        f->gy_n = grid_list(h, s, f->gy);
        /* each grid row's prediction once, not once per item of its band */
        for (uint32_t j = 0; j < f->gy_n; j++) {
            uint32_t y = f->gy[j];
            f->gy_pred[j] = predicted_per_pixel(f, p, y, old_grid_row(f, p, j));
        }
        const uint32_t tile = KDRT__ITEM_COLS;   /* square tiles of grid points */
        for (uint32_t band = 0; band < f->gy_n; band += tile)
            for (uint32_t ca = 0; ca < f->gx_n; ca += KDRT__ITEM_COLS)
                for (uint32_t r0 = band; r0 < f->gy_n && r0 < band + tile; r0 += KDRT__BLOCK)
                    plan_trace_item(f, p, r0, ca);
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
    split(f, pieces, threads);
}

static bool cancelled(const int32_t *cancel)
{
    return __atomic_load_n(cancel, __ATOMIC_RELAXED) != 0;
}

/* Pixels timed together: a run of sixteen of an item's new pixels (item_pixels), one clock
 * read per run instead of per pixel. A clock_gettime costs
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
static void trace_packet(const kdrt__render_ctx *ctx, const uint32_t *x, const uint32_t *y, const float *cx,
                         const float *cy, uint32_t n, float rgb[3 * GROUP], kdrt__counters *counters)
{
    const kdrt_render_options *o = &ctx->opt;
    /* The adaptive mode's levels preview with one centre ray (its own pass comes last); the
     * other modes shade each pixel exactly as kdrt_render() does. */
    if (o->aa_mode == KDRT_AA_ADAPTIVE || o->aa_mode == KDRT_AA_OFF || o->aa_grid <= 1) {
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
}

/* The new pixels of item `item` (grid rows r0 .. r0 + 3, grid columns xa .. xb - 1), skipping
 * the points of the previous level, in packet order: 2 x 2 quads of grid points, column of
 * quads by column of quads (top quad, then bottom quad), each quad's points in the lane order of
 * kdrt_render()'s 2 x 2 groups. Cut into runs of sixteen, this makes every packet but an item's
 * last one full: at the first level a run is a 4 x 4 block, kdrt_render()'s own packet; at the
 * others, where a quad has three new points, a run covers 5 1/3 quads (about 6 x 4 grid points).
 * Packets of the 12 new points of each 4 x 4 block cost about as much as full ones (the walk is
 * shared), which made the job's levels 1.3 - 1.5 times kdrt_render()'s cost per pixel. Into x, y,
 * their rows in the item r and their pixel centres cx, cy (repeated up to a whole number of
 * packets); returns how many. */
static uint32_t item_pixels(const kdrt__prog_frame *f, const kdrt__phase *p, uint32_t item, uint32_t *x,
                            uint32_t *y, uint32_t *r, float *cx, float *cy)
{
    uint32_t r0 = f->rows[item], ca = f->xa[item], cb = f->xb[item], g = 0;
    /* Which points of the item's rows are inside the grid and which rows and columns belong to the
     * previous level (old, skipped where an old row meets an old column) is decided once per row
     * and once per column, not per point (callgrind, bunny job frame: trace_item 22.8M -> 19.5M
     * instructions and 94K -> 49K mispredicted branches; with the masks below and trace_item's
     * single write loop, 18.3M; with the pixel centres made here, 16.9M). The quads pair the rows
     * 0-1 and 2-3: KDRT__BLOCK must be even (kdrt__item_rows_even). */
    /* Bit k = 2 dj + c of these masks is point c (0 left, 1 right) of grid row dj of a quad column. */
    uint32_t ry[KDRT__BLOCK], rows_in = 0, rows_old = 0;
    float fy[KDRT__BLOCK];
    for (uint32_t dj = 0; dj < KDRT__BLOCK; dj++) {
        if (r0 + dj >= f->gy_n) continue;
        ry[dj] = f->gy[r0 + dj];
        fy[dj] = (float)ry[dj] + 0.5f;
        rows_in |= 3u << (2 * dj);
        if (old_grid_row(f, p, r0 + dj)) rows_old |= 3u << (2 * dj);
    }
    const uint32_t left = 0x55u & ((1u << (2 * KDRT__BLOCK)) - 1u), right = left << 1;
    for (uint32_t qc = ca; qc < cb; qc += 2) {
        const uint32_t col[2] = {f->gx[qc], qc + 1 < cb ? f->gx[qc + 1] : 0};
        const float fx[2] = {(float)col[0] + 0.5f, (float)col[1] + 0.5f};
        const uint32_t cols_in = left | (qc + 1 < cb ? right : 0);
        const uint32_t cols_old = (old_grid_col(f, p, qc) ? left : 0) |
                                  (qc + 1 < cb && old_grid_col(f, p, qc + 1) ? right : 0);
        /* a quad of rows 0-1, then of rows 2-3: the points in increasing k */
        for (uint32_t keep = rows_in & cols_in & ~(rows_old & cols_old); keep; keep &= keep - 1) {
            const uint32_t k = (uint32_t)__builtin_ctz(keep), dj = k >> 1;
            x[g] = col[k & 1u];
            y[g] = ry[dj];
            r[g] = dj;
            cx[g] = fx[k & 1u];
            cy[g] = fy[dj];
            g++;
        }
    }
    /* Pixel centres up to a whole packet: the last run's unused lanes repeat the first point. */
    for (uint32_t k = g; g && k % GROUP; k++) {
        cx[k] = cx[0];
        cy[k] = cy[0];
    }
    return g;
}

/* item_pixels' quads take the item's grid rows two by two, and its centres fill whole packets. */
typedef char kdrt__item_rows_even[KDRT__BLOCK % 2 == 0 ? 1 : -1];
typedef char kdrt__item_whole_packets[KDRT__BLOCK * KDRT__ITEM_COLS % GROUP == 0 ? 1 : -1];

static bool trace_item(const kdrt__render_ctx *ctx, kdrt__prog_frame *f, const kdrt__phase *p,
                       uint32_t item, const int32_t *cancel, kdrt__counters *counters)
{
    uint32_t w = f->w;
    double row_time[KDRT__BLOCK] = {0.0}, t = kdrt__now();
    uint32_t row_n[KDRT__BLOCK] = {0};
    uint32_t gx[KDRT__BLOCK * KDRT__ITEM_COLS], gy[KDRT__BLOCK * KDRT__ITEM_COLS], gr[KDRT__BLOCK * KDRT__ITEM_COLS];
    float cx[KDRT__BLOCK * KDRT__ITEM_COLS], cy[KDRT__BLOCK * KDRT__ITEM_COLS];   /* whole packets */
    uint32_t n = item_pixels(f, p, item, gx, gy, gr, cx, cy);
    /* Each run of sixteen is traced as one packet and timed together. */
    for (uint32_t i = 0; i < n; i += GROUP) {
        uint32_t g = n - i < GROUP ? n - i : GROUP;
        if (cancelled(cancel)) return false;
        float rgb[3 * GROUP];
        trace_packet(ctx, gx + i, gy + i, cx + i, cy + i, g, rgb, counters);
        double t1 = kdrt__now();
        float per = (float)((t1 - t) / g);
        /* the writes are timed with the next run; the run's pixels per row are counted and its
         * rows' times added once per run, not once per pixel */
        uint32_t in_row[KDRT__BLOCK] = {0};
        for (uint32_t k = i; k < i + g; k++) {
            size_t at = (size_t)gy[k] * w + gx[k];
            memcpy(f->canvas + 3 * at, rgb + 3 * (k - i), 3 * sizeof(float));
            f->traced[at]++;
            f->cost[at] = per;
            in_row[gr[k]]++;
        }
        for (uint32_t r = 0; r < KDRT__BLOCK; r++) {
            row_time[r] += (double)per * in_row[r];
            row_n[r] += in_row[r];
        }
        t = t1;
    }
    /* Several items (threads) share a row: the row sums are made in kdrt__prog_fold. */
    for (uint32_t r = 0; r < KDRT__BLOCK; r++) {
        f->item_cost[KDRT__BLOCK * item + r] = row_time[r];
        f->item_n[KDRT__BLOCK * item + r] = row_n[r];
    }
    return true;
}

void kdrt__prog_fold(kdrt__prog_frame *f, const kdrt__phase *p)
{
    if (p->kind != KDRT__PHASE_TRACE) return;
    for (uint32_t i = 0; i < f->row_n; i++)
        for (uint32_t r = 0; r < KDRT__BLOCK && f->rows[i] + r < f->gy_n; r++) {
            uint32_t y = f->gy[f->rows[i] + r];
            f->row_cost[y] += f->item_cost[KDRT__BLOCK * i + r];
            f->row_traced[y] += f->item_n[KDRT__BLOCK * i + r];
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

/* A grid row interpolated along x, cell by cell: the grid columns x0 = 0, s, 2s, ... and w - 1
 * copied, the columns between x0 and x1 = min(x0 + s, w - 1) a + fx (b - a), with fx[x] from
 * columns(). Per cell instead of per pixel through ix0 and ix1 (the same expressions, so the
 * same values): callgrind, bunny job frame with a callback, 28 -> 9 instructions per pixel. */
static void interp_x(const float *restrict src, uint32_t w, uint32_t s, const float *restrict fxs,
                     float *restrict dst)
{
    for (uint32_t x0 = 0; x0 < w; x0 += s) {
        const uint32_t x1 = x0 + s < w - 1 ? x0 + s : w - 1;
        const float a0 = src[3 * (size_t)x0], a1 = src[3 * (size_t)x0 + 1], a2 = src[3 * (size_t)x0 + 2];
        const float d0 = src[3 * (size_t)x1] - a0, d1 = src[3 * (size_t)x1 + 1] - a1,
                    d2 = src[3 * (size_t)x1 + 2] - a2;
        float *o = dst + 3 * (size_t)x0;
        o[0] = a0; o[1] = a1; o[2] = a2;
        for (uint32_t x = x0 + 1; x < x1; x++) {
            const float f = fxs[x];
            o += 3;
            o[0] = a0 + f * d0;
            o[1] = a1 + f * d1;
            o[2] = a2 + f * d2;
        }
    }
    memcpy(dst + 3 * ((size_t)w - 1), src + 3 * ((size_t)w - 1), 3 * sizeof(float));   /* on every grid */
}

/* Interpolate the rows [y0, y0 + s) of the image (y0 a multiple of s) into out (the whole
 * image). Bilinear: weights (1-fx)(1-fy), fx(1-fy), (1-fx)fy, fx fy on the four surrounding
 * traced pixels, evaluated as a lerp along x on the two bounding grid rows and one along y
 * between them. Separating it this way does the x lerps once per grid row instead of once per
 * row (per pixel about one multiply-add per channel, vectorisable), with the same floating-point
 * expressions as before: top = a + fx (b - a), out = top + fy (bottom - top). Exact at traced
 * pixels and continuous across cells, so refining never makes a pixel jump. rows[0] and rows[1]
 * are 3 w floats each, the x lerps of the band's top and bottom grid rows; rows[0] already holds
 * the top one when top_ready (the bottom row of the band above). On return rows[0] holds this
 * band's bottom row, for the band below. */
static void interp_band(const float *canvas, uint32_t w, uint32_t h, uint32_t s, uint32_t y0,
                        bool thesis, const uint32_t *ix0, const uint32_t *ix1, const float *fx,
                        float *rows[2], bool top_ready, float *out)
{
    uint32_t y1 = y0 + s < h - 1 ? y0 + s : h - 1;
    uint32_t yend = y0 + s < h ? y0 + s : h;
    if (thesis) {
        for (uint32_t y = y0; y < yend; y++)
            interp_row_thesis(canvas, w, h, s, y, ix0, ix1, fx, out + 3 * (size_t)y * w);
        return;
    }
    size_t rw = 3 * (size_t)w;
    float *top = rows[0], *bottom = rows[1];
    if (!top_ready) interp_x(canvas + (size_t)y0 * rw, w, s, fx, top);
    if (y1 > y0) interp_x(canvas + (size_t)y1 * rw, w, s, fx, bottom);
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
    rows[0] = bottom;
    rows[1] = top;
}

/* The bands y0 = first, first + s, ... < end of the image interpolated in order, each band's top
 * row being the one below it (interp_band). scratch: 6 w floats. */
static void interp_bands(const kdrt__prog_frame *f, uint32_t s, const uint32_t *ix0, const uint32_t *ix1,
                         const float *fx, uint32_t first, uint32_t end, float *scratch, float *out)
{
    float *rows[2] = {scratch, scratch + 3 * (size_t)f->w};
    for (uint32_t y0 = first; y0 < end; y0 += s)
        interp_band(f->canvas, f->w, f->h, s, y0, f->interpolation == KDRT_INTERP_THESIS, ix0, ix1, fx, rows,
                    y0 > first, out);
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
    interp_bands(f, s, ix, ix + w, fx, 0, h, fx + w, out);
    free(ix);
    free(fx);
    return KDRT_OK;
}

/* One work item of phase p. An INTERP band uses rows (interp_band), whose first row already holds
 * its top grid row when after_band: the item before it in the piece was the band above. */
static bool do_item(const kdrt__render_ctx *ctx, kdrt__prog_frame *f, const kdrt__phase *p, uint32_t item,
                    bool after_band, const int32_t *cancel, float *rows[2], kdrt__counters *counters)
{
    uint32_t w = f->w, y = f->rows[item];
    switch (p->kind) {
    case KDRT__PHASE_TRACE: return trace_item(ctx, f, p, item, cancel, counters);
    case KDRT__PHASE_INTERP:
        if (cancelled(cancel)) return false;
        interp_band(f->canvas, w, f->h, p->spacing, y, f->interpolation == KDRT_INTERP_THESIS, f->ix0, f->ix1,
                    f->fx, rows, after_band, image_of(f, p->spacing));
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

bool kdrt__prog_items(const kdrt__render_ctx *ctx, kdrt__prog_frame *f, const kdrt__phase *p, uint32_t first,
                      uint32_t end, const int32_t *cancel, float *scratch, kdrt__counters *counters)
{
    /* INTERP items are consecutive bands: each band's top grid row is the one below it */
    float *rows[2] = {scratch, scratch + 3 * (size_t)f->w};
    for (uint32_t i = first; i < end; i++)
        if (!do_item(ctx, f, p, i, i > first, cancel, rows, counters)) return false;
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
