/* progressive.h - the progressive frame of a render job (kdrt_job): grid levels, the cost
 * buffer, interpolation and the split of each level's work items into pieces by predicted
 * time (after the original design, thesis sec. 2.3-2.4 and 4.2). The threads live in
 * api/job.c; these functions are what one thread does with one work item (a block of 4 grid rows
 * by up to 16 grid columns, a row or a band of rows), plus the serial planning between phases.
 *
 * Grid of level s (s a power of two): the columns X_s = {x : x % s == 0} u {w - 1} and the rows
 * Y_s = {y : y % s == 0} u {h - 1}; its pixels are X_s x Y_s. The last column and row are added
 * so that every pixel lies inside a cell of traced pixels (the thesis left the right and bottom
 * edge strips uninterpolated). X_s contains X_2s, so level s traces only X_s x Y_s minus
 * X_2s x Y_2s: in a row of Y_2s the odd multiples of s (except w - 1), in the other rows all of
 * X_s. Every pixel is thus traced exactly once per frame, at the coarsest level containing it. */
#ifndef KDRT_PROGRESSIVE_H
#define KDRT_PROGRESSIVE_H

#include "render/render.h"

typedef enum kdrt__phase_kind {
    KDRT__PHASE_TRACE = 0,    /* trace the new pixels of a level */
    KDRT__PHASE_INTERP = 1,   /* interpolate the full image from the level's grid */
    KDRT__PHASE_CORNERS = 2,  /* adaptive AA: colours at the (w+1) x (h+1) pixel corners */
    KDRT__PHASE_ADAPTIVE = 3  /* adaptive AA: per-pixel supersampling from its corners */
} kdrt__phase_kind;

typedef struct kdrt__phase {
    kdrt__phase_kind kind;
    uint32_t spacing;         /* TRACE/INTERP: the level's grid spacing */
    bool first;               /* TRACE: the coarsest level (nothing traced before) */
} kdrt__phase;

#define KDRT__MAX_PHASES 40
#define KDRT__BLOCK 4u        /* TRACE: grid rows per work item */
#define KDRT__ITEM_COLS 16u   /* TRACE work items: 4 grid rows by 16 grid columns */

typedef struct kdrt__prog_frame {
    uint32_t w, h;
    size_t capacity;          /* pixels the buffers below hold */
    float *canvas;            /* w*h*3 traced colours (only traced pixels are meaningful) */
    float *image;             /* 2 x w*h*3: interpolated images of alternate levels */
    float *cost;              /* w*h seconds each traced pixel took: the cost buffer */
    uint8_t *traced;          /* w*h times each pixel was traced this frame (for tests) */
    double *row_cost;         /* h: sum of cost over the traced pixels of row y */
    uint32_t *row_traced;     /* h: traced pixels in row y */
    float *corners;           /* (w+1)*(h+1)*3, adaptive AA only */
    float *aa;                /* w*h*3, adaptive AA only */
    size_t aa_capacity;

    /* Plan of the current phase: work items 0..row_n), split into pieces
     * [piece_start[k], piece_start[k+1]) sized by predicted time (kdrt__prog_plan). TRACE: item i is the
     * grid rows gy[rows[i]] .. gy[rows[i] + 3] (those that exist) by the grid columns
     * gx[xa[i]] .. gx[xb[i] - 1], at most KDRT__ITEM_COLS of them. INTERP: the band of image rows
     * from rows[i]; CORNERS, ADAPTIVE: image row rows[i], whole. */
    uint32_t *rows;
    uint32_t *xa, *xb;
    uint32_t row_n;
    uint32_t *gx, *gy;        /* TRACE: the level's grid columns X_s and rows Y_s, ascending */
    uint32_t gx_n, gy_n;
    double *gy_pred;          /* TRACE: predicted seconds per new pixel of grid row gy[j] */
    double *pred;             /* predicted seconds per item (scratch) */
    double *item_cost;        /* TRACE: seconds item i took in each of its grid rows (4 per */
    uint32_t *item_n;         /*   item), and its traced pixels there; summed into row_cost /
                               *   row_traced by kdrt__prog_fold */
    uint32_t *piece_start;    /* pieces + 1 */
    uint32_t piece_n, piece_capacity;
    double predicted_total;   /* sum of pred over the phase, seconds (0 when unknown) */

    /* Interpolation tables of the current INTERP phase, per column: the neighbouring grid
     * columns x0 <= x <= x1 and fx = (x - x0) / (x1 - x0) (0 when x is a grid column). An
     * INTERP phase's work items are bands of rows [y0, y0 + s) (rows[] holds the y0). */
    uint32_t *ix0, *ix1;      /* w */
    float *fx;                /* w */
    int32_t interpolation;    /* kdrt_interpolation */
    float *scratch;           /* pieces x 6 w floats: the INTERP rows of piece k at 6 w k */
} kdrt__prog_frame;

/* Make the buffers hold a w x h frame (adaptive: with corner and AA buffers). Contents are
 * undefined afterwards except traced, row_cost and row_traced, which are zeroed. */
kdrt_status kdrt__prog_frame_reset(kdrt__prog_frame *f, uint32_t w, uint32_t h, uint32_t pieces,
                                   bool adaptive);
void kdrt__prog_frame_free(kdrt__prog_frame *f);

/* The phases of a frame whose first grid spacing is s0: TRACE/INTERP per level down to
 * spacing 1 (no INTERP at spacing 1: every pixel is traced; none at all when !interp: a job
 * without a callback has no one to show the levels to, and kdrt__prog_interp_image makes the
 * image of a level on demand), then CORNERS and ADAPTIVE when adaptive. Returns the number
 * written to out (at most KDRT__MAX_PHASES). */
uint32_t kdrt__prog_phases(uint32_t s0, bool adaptive, bool interp, kdrt__phase *out);

/* Plan phase p into f->rows / f->piece_start with `pieces` pieces for `threads` threads.
 * Pieces are sized by predicted time: the cost buffer of the previous level for TRACE (uniform
 * cost per pixel for the first level), row counts for INTERP. With one piece per thread the
 * pieces are equal; with more, the first `threads` are equal and the rest, smaller and smaller,
 * balance the prediction's error (see split). */
void kdrt__prog_plan(kdrt__prog_frame *f, const kdrt__phase *p, uint32_t pieces, uint32_t threads);

/* Do phase p for the work items [first, end) of the plan, in order (a piece): each item 4 grid
 * rows by up to 16 grid columns (TRACE), an image row (ADAPTIVE), a corner row (CORNERS) or a
 * band of rows (INTERP, using scratch: 6 w floats of the caller's own; consecutive bands share a
 * grid row, interpolated along x once). Returns false when *cancel became nonzero during it (the
 * run is then partly done; the frame is being abandoned). Tracing reads the cancel flag every
 * few pixels, interpolation once per band. */
bool kdrt__prog_items(const kdrt__render_ctx *ctx, kdrt__prog_frame *f, const kdrt__phase *p, uint32_t first,
                      uint32_t end, const int32_t *cancel, float *scratch, kdrt__counters *counters);

/* After phase p finished (serial): add its TRACE items' costs and counts to the row sums. */
void kdrt__prog_fold(kdrt__prog_frame *f, const kdrt__phase *p);

/* The interpolated image of level s (w*h*3 floats into out), computed serially from the canvas:
 * valid once level s was traced, whatever finer levels did since (they never re-trace the
 * pixels of level s). The same values as that level's INTERP phase. */
kdrt_status kdrt__prog_interp_image(const kdrt__prog_frame *f, uint32_t s, float *out);

/* The image a finished phase leaves for display: its half of image after INTERP, canvas after the TRACE
 * of spacing 1, aa after ADAPTIVE; NULL for phases that leave none. */
const float *kdrt__prog_view(const kdrt__prog_frame *f, const kdrt__phase *p);

/* Test hook (internal API): f->traced of a job's last frame, w*h counts, valid while the job is
 * idle. Declared here, defined in api/job.c. */
const uint8_t *kdrt__job_traced(const kdrt_job *job, uint32_t *w, uint32_t *h);
/* Test hook: kdrt__prog_interp_image of the last frame at spacing s (the job must be idle). */
kdrt_status kdrt__job_level_image(const kdrt_job *job, uint32_t spacing, float *out);
/* Test hook: the cost buffer of the last frame (seconds per pixel), valid while idle. */
const float *kdrt__job_cost(const kdrt_job *job);

#endif
