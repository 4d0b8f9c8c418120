/* test_job.c - progressive render jobs: the level sequence and its reports, every pixel traced
 * exactly once in every finished frame (the thesis's appendix E holes) across many start /
 * restart / cancel cycles and 1, 2 and 4 threads, the finished image bit-identical to
 * kdrt_render(), cancellation from the callback, re-entrancy guards, the adaptive pass, and the
 * two interpolations. No assertion depends on timing.
 *
 * The kD-tree builds and the kdrt_render() references run on one thread: they use OpenMP, which
 * ThreadSanitizer cannot see through (false reports), while the jobs use pthreads only. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include <math.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kdrt.h"
#include "render/progressive.h"
#include "testutil.h"

/* ---- scenes ---- */

/* Build on one thread and drop the caller's scene reference. */
static kdrt_tree *build_serial(kdrt_scene *s)
{
    kdrt_build_options bo;
    kdrt_build_options_init(&bo);
    bo.threads = 1;
    kdrt_tree *t = NULL;
    assert_int_equal(kdrt_tree_build(s, &bo, &t), KDRT_OK);
    kdrt_scene_release(s);
    return t;
}

static void add_quad(kdrt_scene *s, const float p[12], uint32_t material)
{
    const uint32_t idx[6] = {0, 1, 2, 0, 2, 3};
    assert_int_equal(kdrt_scene_add_mesh(s, p, 4, idx, 2, NULL, NULL, material, NULL), KDRT_OK);
}

/* A floor, a mirror and a tilted red card under one point light: shadows, a reflection and
 * edges, so pixel costs and colours vary across the image. Never skipped. */
static kdrt_tree *small_scene(void)
{
    kdrt_scene *s = NULL;
    assert_int_equal(kdrt_scene_create(&s), KDRT_OK);
    kdrt_material floor_m, mirror, red;
    kdrt_material_init(&floor_m);
    kdrt_material_init(&mirror);
    kdrt_material_init(&red);
    mirror.reflectivity = 0.8f;
    mirror.illum = 3;
    red.diffuse[0] = 0.9f;
    red.diffuse[1] = red.diffuse[2] = 0.1f;
    red.specular[0] = red.specular[1] = red.specular[2] = 0.5f;
    red.shininess = 40.0f;
    uint32_t mf, mm, mr;
    assert_int_equal(kdrt_scene_add_material(s, &floor_m, "floor", &mf), KDRT_OK);
    assert_int_equal(kdrt_scene_add_material(s, &mirror, "mirror", &mm), KDRT_OK);
    assert_int_equal(kdrt_scene_add_material(s, &red, "red", &mr), KDRT_OK);
    const float floor_p[12] = {-3, 0, 3, 3, 0, 3, 3, 0, -3, -3, 0, -3};
    const float mirror_p[12] = {-2, 0, -2, 2, 0, -2, 2, 2.5f, -2.2f, -2, 2.5f, -2.2f};
    const float card_p[12] = {-0.8f, 0.2f, 0.5f, 0.6f, 0.1f, 0.9f, 0.7f, 1.4f, 0.3f, -0.7f, 1.5f, -0.1f};
    add_quad(s, floor_p, mf);
    add_quad(s, mirror_p, mm);
    add_quad(s, card_p, mr);
    kdrt_light l;
    kdrt_light_init(&l);
    l.position[0] = 1.5f;
    l.position[1] = 3.0f;
    l.position[2] = 2.0f;
    assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_OK);
    return build_serial(s);
}

static kdrt_camera *small_camera(uint32_t w, uint32_t h)
{
    const float eye[3] = {0.3f, 1.6f, 4.5f}, at[3] = {0, 0.7f, 0}, up[3] = {0, 1, 0};
    kdrt_camera *c = NULL;
    assert_int_equal(kdrt_camera_create(eye, at, up, 50.0f, w, h, &c), KDRT_OK);
    return c;
}

static float *reference(kdrt_tree *t, const kdrt_camera *c, const kdrt_render_options *o)
{
    uint32_t w, h;
    assert_int_equal(kdrt_camera_get_lens(c, NULL, &w, &h), KDRT_OK);
    float *img = malloc((size_t)w * h * 3 * sizeof(float));
    assert_non_null(img);
    kdrt_render_options serial = *o;
    serial.threads = 1;   /* the image does not depend on it */
    assert_int_equal(kdrt_render(t, c, &serial, img, NULL), KDRT_OK);
    return img;
}

/* Every pixel traced exactly once in the job's (finished) last frame. */
static void assert_all_traced_once(const kdrt_job *job, uint32_t w, uint32_t h)
{
    uint32_t tw = 0, th = 0;
    const uint8_t *traced = kdrt__job_traced(job, &tw, &th);
    assert_non_null(traced);
    assert_int_equal(tw, w);
    assert_int_equal(th, h);
    for (size_t i = 0; i < (size_t)w * h; i++) {
        if (traced[i] != 1) fail_msg("pixel (%zu, %zu) traced %u times", i % w, i / w, traced[i]);
    }
}

static void assert_image_equal(const kdrt_job *job, const float *ref, uint32_t w, uint32_t h)
{
    float *img = malloc((size_t)w * h * 3 * sizeof(float));
    assert_non_null(img);
    uint32_t iw = 0, ih = 0;
    assert_int_equal(kdrt_job_copy_image(job, img, &iw, &ih), KDRT_OK);
    assert_int_equal(iw, w);
    assert_int_equal(ih, h);
    assert_memory_equal(img, ref, (size_t)w * h * 3 * sizeof(float));
    free(img);
}

/* ---- options and arguments ---- */

/* The split of a level into pieces (kdrt__prog_plan): with one piece per thread, equal
 * predicted time; with more, the first `threads` equal and together three quarters, the rest
 * smaller and smaller; always every item in exactly one piece, in order. A uniform first level
 * of 512 x 512 (4096 items of equal predicted time) makes each share exact to one item. */
static void test_piece_split(void **state)
{
    (void)state;
    const uint32_t cases[][2] = {{2, 2}, {8, 2}, {4, 1}, {12, 3}, {64, 2}};
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        uint32_t pieces = cases[c][0], threads = cases[c][1];
        kdrt__prog_frame f;
        memset(&f, 0, sizeof f);
        assert_int_equal(kdrt__prog_frame_reset(&f, 512, 512, pieces, false), KDRT_OK);
        kdrt__phase p = {KDRT__PHASE_TRACE, 1, true};
        kdrt__prog_plan(&f, &p, pieces, threads);
        assert_int_equal(f.row_n, 4096);
        assert_int_equal(f.piece_n, pieces);
        assert_int_equal(f.piece_start[0], 0);
        assert_int_equal(f.piece_start[pieces], f.row_n);
        double item = f.pred[0], total = f.predicted_total;
        assert_true(fabs(total - 4096.0 * item) < 1e-6 * total);
        double prev = total;
        for (uint32_t k = 0; k < pieces; k++) {
            assert_true(f.piece_start[k] <= f.piece_start[k + 1]);
            double share = 0.0;
            for (uint32_t i = f.piece_start[k]; i < f.piece_start[k + 1]; i++) share += f.pred[i];
            double want;
            if (pieces == threads) want = total / threads;
            else if (k < threads) want = 0.75 * total / threads;
            else want = 0.25 * total * pow(0.5, k - threads) * 0.5 / (1.0 - pow(0.5, pieces - threads));
            if (k + 1 < pieces) {
                if (fabs(share - want) > 1.01 * item)
                    fail_msg("%u pieces, %u threads: piece %u has %.0f items, want %.1f", pieces, threads, k,
                             share / item, want / item);
            }
            if (k >= threads && k + 1 < pieces) assert_true(share <= prev + item);
            prev = share;
        }
        kdrt__prog_frame_free(&f);
    }
}

static void test_options(void **state)
{
    (void)state;
    kdrt_job_options o;
    kdrt_job_options_init(&o);
    assert_int_equal(o.grid_spacing, 32);
    assert_int_equal(o.interpolation, KDRT_INTERP_BILINEAR);
    assert_int_equal(o.pieces_per_thread, 4);
    assert_int_equal(o.render.threads, 0);
    assert_int_equal(o.render.aa_mode, KDRT_AA_OFF);

    kdrt_tree *t = small_scene();
    kdrt_camera *c = small_camera(16, 16);
    kdrt_job *job = (kdrt_job *)&o;
    assert_int_equal(kdrt_job_start(NULL, c, NULL, NULL, NULL, &job), KDRT_ERR_INVALID_ARGUMENT);
    assert_null(job);
    assert_int_equal(kdrt_job_start(t, NULL, NULL, NULL, NULL, &job), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_job_start(t, c, NULL, NULL, NULL, NULL), KDRT_ERR_INVALID_ARGUMENT);
    const uint32_t bad_spacing[] = {0, 3, 12, 2048};
    for (size_t i = 0; i < sizeof bad_spacing / sizeof bad_spacing[0]; i++) {
        kdrt_job_options b = o;
        b.grid_spacing = bad_spacing[i];
        assert_int_equal(kdrt_job_start(t, c, &b, NULL, NULL, &job), KDRT_ERR_INVALID_ARGUMENT);
        assert_null(job);
    }
    kdrt_job_options b = o;
    b.interpolation = 7;
    assert_int_equal(kdrt_job_start(t, c, &b, NULL, NULL, &job), KDRT_ERR_INVALID_ARGUMENT);
    b = o;
    b.pieces_per_thread = 0;
    assert_int_equal(kdrt_job_start(t, c, &b, NULL, NULL, &job), KDRT_ERR_INVALID_ARGUMENT);
    b = o;
    b.render.tile_size = 0;
    assert_int_equal(kdrt_job_start(t, c, &b, NULL, NULL, &job), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_job_wait(NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_job_restart(NULL, c, NULL), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_job_cancel(NULL);
    kdrt_job_destroy(NULL);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

/* ---- levels and reports ---- */

typedef struct record {
    uint32_t count;
    uint32_t spacing[KDRT_JOB_MAX_LEVELS];
    uint32_t level[KDRT_JOB_MAX_LEVELS];
    int32_t final[KDRT_JOB_MAX_LEVELS];
    uint64_t pixels[KDRT_JOB_MAX_LEVELS];
    double seconds[KDRT_JOB_MAX_LEVELS];
    double balance[KDRT_JOB_MAX_LEVELS];
    float *images[KDRT_JOB_MAX_LEVELS];  /* copies of every reported image */
    uint32_t w, h;
    int cancel_at;                       /* level whose callback returns nonzero, -1 none */
    kdrt_job *job;
    kdrt_status wait_from_callback, restart_from_callback, copy_from_callback;
} record;

/* An empty record for a w x h job whose callback cancels at level cancel_at (-1: never). */
static void record_init(record *r, uint32_t w, uint32_t h, int cancel_at)
{
    memset(r, 0, sizeof *r);
    r->w = w;
    r->h = h;
    r->cancel_at = cancel_at;
}

static int record_cb(void *user, const kdrt_job_progress *p)
{
    record *r = user;
    assert_true(r->count < KDRT_JOB_MAX_LEVELS);
    uint32_t i = r->count++;
    r->spacing[i] = p->spacing;
    r->level[i] = p->level;
    r->final[i] = p->final;
    r->pixels[i] = p->pixels_traced;
    r->seconds[i] = p->seconds;
    r->balance[i] = p->balance;
    assert_int_equal(p->width, r->w);
    assert_int_equal(p->height, r->h);
    size_t n = (size_t)p->width * p->height * 3;
    r->images[i] = malloc(n * sizeof(float));
    assert_non_null(r->images[i]);
    memcpy(r->images[i], p->rgb, n * sizeof(float));
    if (r->job) {
        r->wait_from_callback = kdrt_job_wait(r->job);
        r->restart_from_callback = kdrt_job_restart(r->job, NULL, NULL);
        float *copy = malloc(n * sizeof(float));
        r->copy_from_callback = kdrt_job_copy_image(r->job, copy, NULL, NULL);
        if (r->copy_from_callback == KDRT_OK) assert_memory_equal(copy, p->rgb, n * sizeof(float));
        free(copy);
        kdrt_job_stats st;
        assert_int_equal(kdrt_job_get_stats(r->job, &st), KDRT_OK);
        assert_int_equal(st.level_count, p->level + 1);
        assert_int_equal(st.status, KDRT_ERR_INVALID_STATE);
    }
    return (int)i == r->cancel_at;
}

static void record_free(record *r)
{
    for (uint32_t i = 0; i < r->count; i++) free(r->images[i]);
    r->count = 0;
}

static bool on_grid(uint32_t v, uint32_t n, uint32_t s)
{
    return v % s == 0 || v == n - 1;
}

/* The bilinear value at (x, y) of the level of spacing sp, from the traced pixels of ref: the
 * cell's corners are the grid columns x0 <= x <= x1 and rows y0 <= y <= y1 (the multiples of sp
 * and the last column and row), in double precision. */
static void bilinear_at(const float *ref, uint32_t w, uint32_t h, uint32_t sp, uint32_t x, uint32_t y,
                        float out[3])
{
    uint32_t x0 = x / sp * sp, y0 = y / sp * sp;
    uint32_t x1 = x0 + sp < w - 1 ? x0 + sp : w - 1, y1 = y0 + sp < h - 1 ? y0 + sp : h - 1;
    if (x == w - 1) x0 = x1 = x;
    if (y == h - 1) y0 = y1 = y;
    double fx = x1 > x0 ? (double)(x - x0) / (x1 - x0) : 0.0, fy = y1 > y0 ? (double)(y - y0) / (y1 - y0) : 0.0;
    for (int ch = 0; ch < 3; ch++) {
        double a = ref[3 * ((size_t)y0 * w + x0) + ch], b = ref[3 * ((size_t)y0 * w + x1) + ch];
        double c = ref[3 * ((size_t)y1 * w + x0) + ch], d = ref[3 * ((size_t)y1 * w + x1) + ch];
        out[ch] = (float)((1 - fy) * ((1 - fx) * a + fx * b) + fy * ((1 - fx) * c + fx * d));
    }
}

static void check_levels(int interpolation)
{
    kdrt_tree *t = small_scene();
    const uint32_t w = 75, h = 41;   /* not multiples of any spacing */
    kdrt_camera *c = small_camera(w, h);
    kdrt_job_options o;
    kdrt_job_options_init(&o);
    o.render.threads = 2;
    o.interpolation = interpolation;
    float *ref = reference(t, c, &o.render);

    record r;
    record_init(&r, w, h, -1);
    kdrt_job *job = NULL;
    assert_int_equal(kdrt_job_start(t, c, &o, record_cb, &r, &job), KDRT_OK);
    assert_int_equal(kdrt_job_wait(job), KDRT_OK);
    /* A second frame whose callback also calls back into the job (r is written only while the
     * job is idle; the restart orders it before the callbacks). */
    record_free(&r);
    r.job = job;
    assert_int_equal(kdrt_job_restart(job, NULL, NULL), KDRT_OK);
    assert_int_equal(kdrt_job_wait(job), KDRT_OK);

    const uint32_t spacings[] = {32, 16, 8, 4, 2, 1};
    assert_int_equal(r.count, 6);
    for (uint32_t i = 0; i < r.count; i++) {
        assert_int_equal(r.spacing[i], spacings[i]);
        assert_int_equal(r.level[i], i);
        assert_int_equal(r.final[i], i + 1 == r.count);
        /* the pixels of the level's grid, exactly */
        uint64_t expect = 0;
        for (uint32_t y = 0; y < h; y++)
            for (uint32_t x = 0; x < w; x++) expect += on_grid(x, w, spacings[i]) && on_grid(y, h, spacings[i]);
        assert_int_equal(r.pixels[i], expect);
        assert_true(r.balance[i] >= 1.0 - 1e-9);
        if (i) assert_true(r.seconds[i] >= r.seconds[i - 1]);
        /* traced pixels show their final colour at once; all pixels are finite */
        for (uint32_t y = 0; y < h; y++)
            for (uint32_t x = 0; x < w; x++) {
                size_t k = 3 * ((size_t)y * w + x);
                for (int ch = 0; ch < 3; ch++) assert_true(isfinite(r.images[i][k + ch]));
                if (on_grid(x, w, spacings[i]) && on_grid(y, h, spacings[i]))
                    assert_memory_equal(r.images[i] + k, ref + k, 3 * sizeof(float));
            }
    }
    if (interpolation == KDRT_INTERP_BILINEAR) {
        /* bilinear: a pixel halfway between two traced neighbours on a grid row is their mean */
        const float *img = r.images[2];   /* spacing 8 */
        size_t a = 3 * (size_t)8, b = 3 * (size_t)16, m = 3 * (size_t)12;
        for (int ch = 0; ch < 3; ch++)
            assert_float_equal(img[m + ch], 0.5f * (ref[a + ch] + ref[b + ch]), 1e-6f);
        /* and every pixel of every level is the bilinear blend of its cell's four corners */
        for (uint32_t i = 0; i + 1 < r.count; i++)
            for (uint32_t y = 0; y < h; y++)
                for (uint32_t x = 0; x < w; x++) {
                    float want[3];
                    bilinear_at(ref, w, h, spacings[i], x, y, want);
                    for (int ch = 0; ch < 3; ch++)
                        assert_float_equal(r.images[i][3 * ((size_t)y * w + x) + ch], want[ch], 1e-5f);
                }
    }
    assert_memory_equal(r.images[r.count - 1], ref, (size_t)w * h * 3 * sizeof(float));
    assert_all_traced_once(job, w, h);
    assert_image_equal(job, ref, w, h);
    /* the calls refused inside the callback */
    assert_int_equal(r.wait_from_callback, KDRT_ERR_INVALID_STATE);
    assert_int_equal(r.restart_from_callback, KDRT_ERR_INVALID_STATE);
    assert_int_equal(r.copy_from_callback, KDRT_OK);

    kdrt_job_stats st;
    assert_int_equal(kdrt_job_get_stats(job, &st), KDRT_OK);
    assert_int_equal(st.status, KDRT_OK);
    assert_int_equal(st.threads, 2);
    assert_int_equal(st.level_count, 6);
    assert_int_equal(st.pixels_traced, (uint64_t)w * h);
    assert_int_equal(st.render.primary_rays, (uint64_t)w * h);
    uint64_t sum = 0;
    for (uint32_t i = 0; i < st.level_count; i++) {
        sum += st.levels[i].pixels;
        assert_int_equal(st.levels[i].spacing, spacings[i]);
        assert_true(st.levels[i].busy_max >= st.levels[i].busy_mean);
        if (i > 0) assert_true(st.levels[i].predicted > 0.0);
    }
    assert_int_equal(sum, (uint64_t)w * h);
    const float *cost = kdrt__job_cost(job);
    assert_non_null(cost);
    for (size_t i = 0; i < (size_t)w * h; i++) assert_true(cost[i] >= 0.0f);

    record_free(&r);
    kdrt_job_destroy(job);
    free(ref);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

static void test_levels_bilinear(void **state)
{
    (void)state;
    check_levels(KDRT_INTERP_BILINEAR);
}

static void test_levels_thesis(void **state)
{
    (void)state;
    check_levels(KDRT_INTERP_THESIS);
}

/* ---- finished frames equal kdrt_render, for threads, spacings, sizes and AA modes ---- */

static void test_equals_render(void **state)
{
    (void)state;
    kdrt_tree *t = small_scene();
    const uint32_t sizes[][2] = {{1, 1}, {2, 3}, {33, 17}, {64, 64}, {97, 130}};
    const uint32_t spacings[] = {1, 2, 32, 128};
    const int threads[] = {1, 2, 4};
    const int aa[] = {KDRT_AA_OFF, KDRT_AA_ADAPTIVE, KDRT_AA_JITTER};
    for (size_t si = 0; si < sizeof sizes / sizeof sizes[0]; si++) {
        uint32_t w = sizes[si][0], h = sizes[si][1];
        kdrt_camera *c = small_camera(w, h);
        for (size_t ai = 0; ai < 3; ai++) {
            kdrt_job_options o;
            kdrt_job_options_init(&o);
            o.render.aa_mode = aa[ai];
            o.render.aa_grid = 2;
            float *ref = reference(t, c, &o.render);
            for (size_t ti = 0; ti < 3; ti++)
                for (size_t pi = 0; pi < sizeof spacings / sizeof spacings[0]; pi++) {
                    o.render.threads = threads[ti];
                    o.grid_spacing = spacings[pi];
                    o.pieces_per_thread = (uint32_t)(1 + pi);
                    kdrt_job *job = NULL;
                    assert_int_equal(kdrt_job_start(t, c, &o, NULL, NULL, &job), KDRT_OK);
                    assert_int_equal(kdrt_job_wait(job), KDRT_OK);
                    assert_all_traced_once(job, w, h);
                    assert_image_equal(job, ref, w, h);
                    kdrt_job_destroy(job);
                }
            free(ref);
        }
        kdrt_camera_release(c);
    }
    kdrt_tree_release(t);
}

/* ---- many start / restart / cancel cycles ---- */

typedef struct cycle_state {
    int cancel_level;    /* the callback of this level cancels; -1 never */
    int calls;
    int after_cancel;    /* callbacks seen after returning nonzero (must stay 0) */
    bool cancelled;
} cycle_state;

/* The main thread changes the state while frames may still run (a restart without a wait), so
 * every field is accessed atomically. */
#define LOAD(x) __atomic_load_n(&(x), __ATOMIC_SEQ_CST)
#define STORE(x, v) __atomic_store_n(&(x), (v), __ATOMIC_SEQ_CST)

static int cycle_cb(void *user, const kdrt_job_progress *p)
{
    cycle_state *cs = user;
    if (LOAD(cs->cancelled)) __atomic_add_fetch(&cs->after_cancel, 1, __ATOMIC_SEQ_CST);
    __atomic_add_fetch(&cs->calls, 1, __ATOMIC_SEQ_CST);
    if ((int)p->level == LOAD(cs->cancel_level)) {
        STORE(cs->cancelled, true);
        return 1;
    }
    return 0;
}

static void test_cycles(void **state)
{
    (void)state;
    kdrt_tree *t = small_scene();
    const uint32_t w = 70, h = 53;
    kdrt_camera *cams[2] = {small_camera(w, h), small_camera(w, h)};
    assert_int_equal(kdrt_camera_orbit(cams[1], NULL, KDRT_DIRECTION_LEFT, 20.0f), KDRT_OK);
    kdrt_job_options o;
    kdrt_job_options_init(&o);
    float *ref[2] = {reference(t, cams[0], &o.render), reference(t, cams[1], &o.render)};
    const int threads[] = {1, 2, 4};
    uint64_t rng = 12345;
    int finished = 0, cancelled = 0;
    for (size_t ti = 0; ti < 3; ti++) {
        o.render.threads = threads[ti];
        cycle_state cs = {-1, 0, 0, false};
        kdrt_job *job = NULL;
        assert_int_equal(kdrt_job_start(t, cams[0], &o, cycle_cb, &cs, &job), KDRT_OK);
        int cam = 0;
        for (int cycle = 0; cycle < 60; cycle++) {
            rng = rng * 6364136223846793005ull + 1442695040888963407ull;
            int action = (int)((rng >> 33) % 4);
            /* 0: restart at once (cancels mid-frame), 1: cancel then wait, 2: let it finish,
             * 3: the callback cancels at a random level */
            /* the state for the next frame is set while the job is idle */
            kdrt_job_cancel(job);
            (void)kdrt_job_wait(job);
            STORE(cs.cancel_level, action == 3 ? (int)((rng >> 40) % 6) : -1);
            STORE(cs.cancelled, false);
            STORE(cs.after_cancel, 0);
            cam = (int)((rng >> 20) & 1);
            o.pieces_per_thread = (uint32_t)(1 + ((rng >> 50) % 4));
            assert_int_equal(kdrt_job_restart(job, cams[cam], &o), KDRT_OK);
            if (action == 0) {
                /* a camera change while the frame runs: restart again at once */
                cam ^= 1;
                assert_int_equal(kdrt_job_restart(job, cams[cam], NULL), KDRT_OK);
                continue;
            }
            if (action == 1) kdrt_job_cancel(job);
            kdrt_status s = kdrt_job_wait(job);
            assert_true(s == KDRT_OK || s == KDRT_ERR_CANCELLED);
            assert_int_equal(LOAD(cs.after_cancel), 0);
            uint32_t tw, th;
            const uint8_t *traced = kdrt__job_traced(job, &tw, &th);
            assert_non_null(traced);
            if (s == KDRT_OK) {
                finished++;
                assert_all_traced_once(job, w, h);
                assert_image_equal(job, ref[cam], w, h);
            } else {
                cancelled++;
                for (size_t i = 0; i < (size_t)w * h; i++) assert_true(traced[i] <= 1);
            }
        }
        /* the last frame, left to finish */
        STORE(cs.cancel_level, -1);
        assert_int_equal(kdrt_job_restart(job, cams[cam], NULL), KDRT_OK);
        assert_int_equal(kdrt_job_wait(job), KDRT_OK);
        assert_all_traced_once(job, w, h);
        assert_image_equal(job, ref[cam], w, h);
        kdrt_job_destroy(job);
    }
    assert_true(finished > 0);
    assert_true(cancelled > 0);
    free(ref[0]);
    free(ref[1]);
    kdrt_camera_release(cams[0]);
    kdrt_camera_release(cams[1]);
    kdrt_tree_release(t);
}

/* A callback that cancels: no further reports, wait says cancelled, and the last reported image
 * is still whole (the next level's interpolation writes the other image buffer). */
static void test_cancel_from_callback(void **state)
{
    (void)state;
    kdrt_tree *t = small_scene();
    const uint32_t w = 90, h = 60;
    kdrt_camera *c = small_camera(w, h);
    for (int threads = 1; threads <= 4; threads *= 2)
        for (int at = 0; at < 5; at++) {
            kdrt_job_options o;
            kdrt_job_options_init(&o);
            o.render.threads = threads;
            record r;
            record_init(&r, w, h, at);
            kdrt_job *job = NULL;
            assert_int_equal(kdrt_job_start(t, c, &o, record_cb, &r, &job), KDRT_OK);
            assert_int_equal(kdrt_job_wait(job), KDRT_ERR_CANCELLED);
            assert_int_equal(r.count, (uint32_t)at + 1);
            assert_image_equal(job, r.images[at], w, h);
            kdrt_job_stats st;
            assert_int_equal(kdrt_job_get_stats(job, &st), KDRT_OK);
            assert_int_equal(st.status, KDRT_ERR_CANCELLED);
            uint32_t tw, th;
            const uint8_t *traced = kdrt__job_traced(job, &tw, &th);
            for (size_t i = 0; i < (size_t)w * h; i++) assert_true(traced[i] <= 1);
            record_free(&r);
            kdrt_job_destroy(job);
        }
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

/* Destroy while frames are running (ASan: nothing leaked; TSan: no race on teardown). */
static void test_destroy_running(void **state)
{
    (void)state;
    kdrt_tree *t = small_scene();
    kdrt_camera *c = small_camera(200, 150);
    for (int threads = 1; threads <= 4; threads *= 2) {
        kdrt_job_options o;
        kdrt_job_options_init(&o);
        o.render.threads = threads;
        kdrt_job *job = NULL;
        assert_int_equal(kdrt_job_start(t, c, &o, NULL, NULL, &job), KDRT_OK);
        kdrt_job_destroy(job);
        assert_int_equal(kdrt_job_start(t, c, &o, NULL, NULL, &job), KDRT_OK);
        assert_int_equal(kdrt_job_restart(job, NULL, NULL), KDRT_OK);
        kdrt_job_cancel(job);
        kdrt_job_destroy(job);
    }
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

/* The job keeps the tree alive; restart picks up changed lights and a new image size. */
static void test_restart_scene_change(void **state)
{
    (void)state;
    kdrt_tree *t = small_scene();
    kdrt_camera *c = small_camera(40, 30);
    kdrt_job_options o;
    kdrt_job_options_init(&o);
    o.render.threads = 2;
    kdrt_job *job = NULL;

    /* the tree released by its owner right after the start: the job's reference keeps it */
    kdrt_tree_retain(t);
    assert_int_equal(kdrt_job_start(t, c, &o, NULL, NULL, &job), KDRT_OK);
    kdrt_tree_release(t);
    assert_int_equal(kdrt_job_wait(job), KDRT_OK);
    kdrt_job_cancel(job);
    assert_int_equal(kdrt_job_wait(job), KDRT_OK);   /* already finished: stays OK */

    kdrt_scene *scene = kdrt_tree_scene(t);
    kdrt_light l;
    kdrt_light_init(&l);
    l.position[1] = 5.0f;
    l.color[1] = 0.2f;
    assert_int_equal(kdrt_scene_add_light(scene, &l, NULL), KDRT_OK);
    assert_int_equal(kdrt_camera_set_size(c, 31, 19), KDRT_OK);
    float *ref = reference(t, c, &o.render);
    assert_int_equal(kdrt_job_restart(job, c, NULL), KDRT_OK);
    assert_int_equal(kdrt_job_wait(job), KDRT_OK);
    kdrt_job_stats st;
    assert_int_equal(kdrt_job_get_stats(job, &st), KDRT_OK);
    assert_int_equal(st.frame, 2);
    assert_all_traced_once(job, 31, 19);
    assert_image_equal(job, ref, 31, 19);
    free(ref);

    /* The job keeps its prepared lights across restarts while lights and materials are unchanged
     * (a camera move), and prepares them again when a material changes: a camera move, then a
     * material made emissive (an area light), then the light removed, each equal to kdrt_render. */
    for (int step = 0; step < 5; step++) {
        kdrt_scene_info si;
        assert_int_equal(kdrt_scene_get_info(scene, &si), KDRT_OK);
        kdrt_material m;
        assert_int_equal(kdrt_scene_get_material(scene, 0, &m), KDRT_OK);
        if (step == 0 || step == 3) {
            assert_int_equal(kdrt_camera_orbit(c, NULL, KDRT_DIRECTION_LEFT, 10.0f), KDRT_OK);
        } else if (step == 1) {
            /* no lights: emissive materials become the lights */
            while (si.light_count) assert_int_equal(kdrt_scene_remove_light(scene, --si.light_count), KDRT_OK);
            m.emission[0] = m.emission[1] = m.emission[2] = 0.7f;
            assert_int_equal(kdrt_scene_set_material(scene, 0, &m), KDRT_OK);
        } else if (step == 2 || step == 4) {
            m.emission[1] = step == 2 ? 3.0f : 0.1f;   /* only the material changes */
            assert_int_equal(kdrt_scene_set_material(scene, 0, &m), KDRT_OK);
        }
        ref = reference(t, c, &o.render);
        assert_int_equal(kdrt_job_restart(job, c, NULL), KDRT_OK);
        assert_int_equal(kdrt_job_wait(job), KDRT_OK);
        assert_all_traced_once(job, 31, 19);
        assert_image_equal(job, ref, 31, 19);
        free(ref);
    }
    kdrt_job_destroy(job);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

/* On a real mesh: the finished frame equals kdrt_render, and bilinear interpolation has a lower
 * mean error than the thesis weights at every level above spacing 2 (deterministic images). */
static double mean_abs_error(const float *a, const float *b, size_t n)
{
    double e = 0.0;
    for (size_t i = 0; i < n; i++) {
        double x = a[i] < 0 ? 0 : a[i] > 1 ? 1 : a[i], y = b[i] < 0 ? 0 : b[i] > 1 ? 1 : b[i];
        e += fabs(x - y);
    }
    return e / (double)n;
}

static void test_bunny_interpolation(void **state)
{
    (void)state;
    char buf[4096];
    const char *path = kdrt_test_scene_path("stanford-bunny.obj", buf, sizeof buf);
    if (!path) skip();
    kdrt_scene *s = NULL;
    assert_int_equal(kdrt_scene_load(path, NULL, &s), KDRT_OK);
    kdrt_scene_retain(s);
    kdrt_tree *t = build_serial(s);
    const float eye[3] = {0, 0.1f, 1}, at[3] = {0, 0.1f, 0}, up[3] = {0, 1, 0};
    kdrt_camera *c = NULL;
    assert_int_equal(kdrt_camera_create(eye, at, up, 45.0f, 128, 128, &c), KDRT_OK);
    assert_int_equal(kdrt_camera_fit_scene(c, s), KDRT_OK);
    kdrt_scene_release(s);
    kdrt_job_options o;
    kdrt_job_options_init(&o);
    float *ref = reference(t, c, &o.render);
    record r[2];
    for (int m = 0; m < 2; m++) {
        record_init(&r[m], 128, 128, -1);
        o.interpolation = m;
        kdrt_job *job = NULL;
        assert_int_equal(kdrt_job_start(t, c, &o, record_cb, &r[m], &job), KDRT_OK);
        assert_int_equal(kdrt_job_wait(job), KDRT_OK);
        assert_all_traced_once(job, 128, 128);
        assert_image_equal(job, ref, 128, 128);
        kdrt_job_destroy(job);
    }
    assert_int_equal(r[0].count, r[1].count);
    for (uint32_t i = 0; i + 1 < r[0].count; i++) {
        double e_bilinear = mean_abs_error(r[0].images[i], ref, 128 * 128 * 3);
        double e_thesis = mean_abs_error(r[1].images[i], ref, 128 * 128 * 3);
        print_message("spacing %2u: MAE bilinear %.5f thesis %.5f\n", r[0].spacing[i], e_bilinear, e_thesis);
        /* at spacing 2 the two coincide (midpoints of an edge or of a cell weigh alike) */
        if (r[0].spacing[i] > 2) assert_true(e_bilinear < e_thesis);
        else assert_true(e_bilinear <= e_thesis * (1.0 + 1e-4));
    }
    record_free(&r[0]);
    record_free(&r[1]);
    free(ref);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

/* A job without a callback skips the interpolation phases; the image of a level made on demand
 * (what kdrt_job_copy_image returns for a cancelled frame) equals what the interpolation phase
 * of a job with a callback reported, bit for bit, for both interpolations and 1 and 2 threads.
 * And a cancelled callback-free frame either has no image yet or a finite one. */
static void test_interpolation_on_demand(void **state)
{
    (void)state;
    kdrt_tree *t = small_scene();
    const uint32_t w = 75, h = 41;
    kdrt_camera *c = small_camera(w, h);
    float *img = malloc((size_t)w * h * 3 * sizeof(float));
    assert_non_null(img);
    for (int m = 0; m < 2; m++)
        for (int threads = 1; threads <= 2; threads++) {
            kdrt_job_options o;
            kdrt_job_options_init(&o);
            o.render.threads = threads;
            o.interpolation = m;
            record r;
            record_init(&r, w, h, -1);
            kdrt_job *job = NULL;
            assert_int_equal(kdrt_job_start(t, c, &o, record_cb, &r, &job), KDRT_OK);
            assert_int_equal(kdrt_job_wait(job), KDRT_OK);
            assert_int_equal(r.count, 6);
            for (uint32_t i = 0; i + 1 < r.count; i++) {
                assert_int_equal(kdrt__job_level_image(job, r.spacing[i], img), KDRT_OK);
                assert_memory_equal(img, r.images[i], (size_t)w * h * 3 * sizeof(float));
            }
            record_free(&r);
            kdrt_job_destroy(job);
        }
    kdrt_job_options o;
    kdrt_job_options_init(&o);
    o.render.threads = 2;
    kdrt_job *job = NULL;
    assert_int_equal(kdrt_job_start(t, c, &o, NULL, NULL, &job), KDRT_OK);
    for (int cycle = 0; cycle < 20; cycle++) {
        kdrt_job_cancel(job);
        kdrt_status s = kdrt_job_wait(job);
        assert_true(s == KDRT_OK || s == KDRT_ERR_CANCELLED);
        s = kdrt_job_copy_image(job, img, NULL, NULL);
        assert_true(s == KDRT_OK || s == KDRT_ERR_INVALID_STATE);
        if (s == KDRT_OK)
            for (size_t i = 0; i < (size_t)w * h * 3; i++) assert_true(isfinite(img[i]));
        assert_int_equal(kdrt_job_restart(job, NULL, NULL), KDRT_OK);
    }
    assert_int_equal(kdrt_job_wait(job), KDRT_OK);
    float *ref = reference(t, c, &o.render);
    assert_int_equal(kdrt_job_copy_image(job, img, NULL, NULL), KDRT_OK);
    assert_memory_equal(img, ref, (size_t)w * h * 3 * sizeof(float));
    assert_all_traced_once(job, w, h);
    free(ref);
    kdrt_job_destroy(job);
    free(img);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_options),
        cmocka_unit_test(test_piece_split),
        cmocka_unit_test(test_levels_bilinear),
        cmocka_unit_test(test_levels_thesis),
        cmocka_unit_test(test_equals_render),
        cmocka_unit_test(test_cycles),
        cmocka_unit_test(test_cancel_from_callback),
        cmocka_unit_test(test_destroy_running),
        cmocka_unit_test(test_restart_scene_change),
        cmocka_unit_test(test_bunny_interpolation),
        cmocka_unit_test(test_interpolation_on_demand),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
