/* test_stress.c - progressive jobs and concurrent queries under load:
 *   - KDRT_STRESS_CYCLES cycles (default 1,000 in the unit suite; the slow suite's 'stress-slow'
 *     runs 10,000) of start / random camera move / cancel /
 *     restart of a progressive job on a shared scene, with 2 and 4 worker threads: every frame
 *     that completes was traced exactly once per pixel (some also compared bit for bit with
 *     kdrt_render()), no worker thread outlives its job, and the cancel latency (kdrt_job_cancel
 *     until kdrt_job_wait returns, over frames that were still running) is reported as median
 *     and 99th percentile. Leaks are the
 *     sanitizer build's and scripts/valgrind.sh's business; a deadlock hits the test timeout.
 *   - Four threads querying one tree (closest and any hit, single rays and batches) while
 *     another thread renders from it: answers bit-identical to the single-threaded ones.
 *   - Determinism on a scene with materials and an area light: the .kdtree file, kdrt_render()
 *     and a job's final image are byte-identical for 1, 2 and 4 threads. (test_format checks the
 *     file on the bunny, test_render the renderer over schedules, test_job the jobs on its own
 *     scene; this adds the combination on a shared scene.)
 * No assertion depends on timing. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>
#include <dirent.h>
#include <math.h>
#include <pthread.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "kdrt.h"
#include "render/progressive.h"
#include "testutil.h"

static uint64_t rng_state = 0x2545f4914f6cdd1dull;
static uint32_t rng_u32(void)
{
    rng_state = rng_state * 6364136223846793005ull + 1442695040888963407ull;
    return (uint32_t)(rng_state >> 32);
}
static float rng_unit(void) { return (float)(rng_u32() >> 8) * (1.0f / 16777216.0f); }

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int thread_count(void)
{
    DIR *d = opendir("/proc/self/task");
    if (!d) return -1;
    int n = 0;
    for (struct dirent *e; (e = readdir(d));)
        if (e->d_name[0] != '.') n++;
    closedir(d);
    return n;
}

static kdrt_tree *load_tree(const char *name, int threads)
{
    char buf[1024];
    const char *path = kdrt_test_scene_path(name, buf, sizeof buf);
    if (!path) return NULL;
    kdrt_scene *s = NULL;
    assert_int_equal(kdrt_scene_load(path, NULL, &s), KDRT_OK);
    kdrt_build_options o;
    kdrt_build_options_init(&o);
    o.threads = threads;
    kdrt_tree *t = NULL;
    assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_OK);
    kdrt_scene_release(s);
    return t;
}

static kdrt_camera *fitted_camera(const kdrt_tree *t, uint32_t w, uint32_t h)
{
    const float eye[3] = {0.3f, 0.4f, 3}, at[3] = {0, 0, 0}, up[3] = {0, 1, 0};
    kdrt_camera *c = NULL;
    assert_int_equal(kdrt_camera_create(eye, at, up, 45, w, h, &c), KDRT_OK);
    assert_int_equal(kdrt_camera_fit_scene(c, kdrt_tree_scene(t)), KDRT_OK);
    return c;
}

static void check_traced_once(const kdrt_job *job, uint32_t w, uint32_t h)
{
    uint32_t tw = 0, th = 0;
    const uint8_t *traced = kdrt__job_traced(job, &tw, &th);
    assert_non_null(traced);
    assert_int_equal(tw, w);
    assert_int_equal(th, h);
    for (size_t i = 0; i < (size_t)w * h; i++)
        if (traced[i] != 1) fail_msg("pixel (%zu, %zu) traced %u times", i % w, i / w, traced[i]);
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* A random small navigation step; invalid results (which the camera refuses) are simply
 * skipped, the camera stays valid either way. */
static void random_move(kdrt_camera *c)
{
    kdrt_direction d = (kdrt_direction)(rng_u32() % 4);
    float deg = 1.0f + 20.0f * rng_unit();
    switch (rng_u32() % 3) {
    case 0: (void)kdrt_camera_orbit(c, NULL, d, deg); break;
    case 1: (void)kdrt_camera_tilt(c, d, deg * 0.2f); break;
    default: (void)kdrt_camera_zoom(c, 0.8f + 0.4f * rng_unit()); break;
    }
}

static void spin_for(double seconds)
{
    double end = now() + seconds;
    while (now() < end) {
    }
}

static void test_job_cycles(void **state)
{
    (void)state;
    kdrt_tree *t = load_tree("cornell-box/CornellBox-Original.obj", 0);
    if (!t) skip();
    const char *env = getenv("KDRT_STRESS_CYCLES");
    const int cycles = env ? atoi(env) : 1000;
    const uint32_t w = 128, h = 96;
    const int pool_sizes[] = {2, 4};
    double *latency = malloc(sizeof(double) * (size_t)(cycles > 0 ? cycles : 1));
    float *ref = malloc(sizeof(float) * w * h * 3), *img = malloc(sizeof(float) * w * h * 3);
    assert_non_null(latency);
    assert_non_null(ref);
    assert_non_null(img);
    for (int pi = 0; pi < 2; pi++) {
        kdrt_camera *cam = fitted_camera(t, w, h);
        kdrt_camera *home = fitted_camera(t, w, h);
        kdrt_job_options o;
        kdrt_job_options_init(&o);
        o.render.threads = pool_sizes[pi];
        o.render.area_light_samples = 4;
        /* The reference renders below use an OpenMP pool of this size, which libgomp keeps
         * (and resizes when another size is asked for): let it reach that size first, so that
         * the thread count changes only with the job's own pool. */
        assert_int_equal(kdrt_render(t, cam, &o.render, ref, NULL), KDRT_OK);
        const int baseline_threads = thread_count();
        kdrt_job *job = NULL;
        assert_int_equal(kdrt_job_start(t, cam, &o, NULL, NULL, &job), KDRT_OK);
        assert_int_equal(thread_count(), baseline_threads + pool_sizes[pi]);
        int finished = 0, cancelled = 0, restarted = 0, compared = 0, n_lat = 0;
        double t0 = now();
        for (int cycle = 0; cycle < cycles; cycle++) {
            if (rng_u32() % 64 == 0) {
                /* back to a known view now and then, so the moves never drift far away */
                float e[3], a[3], u[3];
                assert_int_equal(kdrt_camera_get_view(home, e, a, u), KDRT_OK);
                assert_int_equal(kdrt_camera_set_view(cam, e, a, u), KDRT_OK);
            } else {
                random_move(cam);
            }
            o.grid_spacing = 1u << (rng_u32() % 6);
            o.pieces_per_thread = 1 + rng_u32() % 4;
            assert_int_equal(kdrt_job_restart(job, cam, &o), KDRT_OK);
            uint32_t action = rng_u32() % 8;
            if (action < 3) {
                restarted++; /* the next restart cancels this frame wherever it is */
                continue;
            }
            kdrt_status st;
            if (action < 6) {
                spin_for(2e-3 * rng_unit());
                double c0 = now();
                kdrt_job_cancel(job);
                st = kdrt_job_wait(job);
                /* latency of frames actually interrupted (not of those already done) */
                if (st == KDRT_ERR_CANCELLED) latency[n_lat++] = now() - c0;
            } else {
                st = kdrt_job_wait(job);
            }
            assert_true(st == KDRT_OK || st == KDRT_ERR_CANCELLED);
            if (st == KDRT_ERR_CANCELLED) {
                cancelled++;
                continue;
            }
            finished++;
            check_traced_once(job, w, h);
            if (finished % 200 == 1) {
                /* the completed image is exactly the one-shot render of the same view */
                assert_int_equal(kdrt_render(t, cam, &o.render, ref, NULL), KDRT_OK);
                assert_int_equal(kdrt_job_copy_image(job, img, NULL, NULL), KDRT_OK);
                assert_memory_equal(img, ref, sizeof(float) * w * h * 3);
                compared++;
            }
        }
        /* a last frame left to finish */
        assert_int_equal(kdrt_job_restart(job, home, &o), KDRT_OK);
        assert_int_equal(kdrt_job_wait(job), KDRT_OK);
        check_traced_once(job, w, h);
        double elapsed = now() - t0;
        kdrt_job_destroy(job);
        /* the pool is gone with the job */
        assert_int_equal(thread_count(), baseline_threads);
        qsort(latency, (size_t)n_lat, sizeof *latency, cmp_double);
        double median = n_lat ? latency[n_lat / 2] : 0, p99 = n_lat ? latency[(size_t)(n_lat * 0.99)] : 0;
        print_message("%d threads: %d cycles in %.1f s: %d finished (%d compared with kdrt_render), "
                      "%d cancelled, %d restarted mid-frame; cancel latency median %.1f us, "
                      "p99 %.1f us, max %.1f us (%d frames interrupted)\n",
                      pool_sizes[pi], cycles, elapsed, finished, compared, cancelled, restarted,
                      1e6 * median, 1e6 * p99, n_lat ? 1e6 * latency[n_lat - 1] : 0.0, n_lat);
        if (cycles >= 100) {
            assert_true(finished > 0);
            assert_true(cancelled + restarted > 0);
        }
        kdrt_camera_release(cam);
        kdrt_camera_release(home);
    }
    free(latency);
    free(ref);
    free(img);
    kdrt_tree_release(t);
}

/* ---- many readers of one tree while a render runs ---- */

typedef struct query_set {
    const kdrt_tree *tree;
    size_t n;
    float *org, *dir;
    kdrt_hit *hit;        /* single-threaded answers */
    uint8_t *occluded;
    int mismatches;
    int rounds;
    int use_batch;
    int offset;
} query_set;

static void *query_thread(void *arg)
{
    query_set *q = arg;
    float *t = NULL, *u = NULL, *v = NULL;
    uint32_t *prim = NULL;
    uint8_t *occ = NULL;
    if (q->use_batch) {
        t = malloc(q->n * sizeof *t);
        u = malloc(q->n * sizeof *u);
        v = malloc(q->n * sizeof *v);
        prim = malloc(q->n * sizeof *prim);
        occ = malloc(q->n);
        if (!t || !u || !v || !prim || !occ) abort();
    }
    for (int r = 0; r < q->rounds; r++) {
        if (q->use_batch) {
            kdrt_ray_batch b = {q->n, q->org, q->dir, NULL, NULL, 0.0f, INFINITY};
            if (kdrt_tree_intersect_batch(q->tree, &b, t, prim, u, v, 2) != KDRT_OK) abort();
            if (kdrt_tree_occluded_batch(q->tree, &b, occ, 2) != KDRT_OK) abort();
            for (size_t i = 0; i < q->n; i++) {
                const kdrt_hit *h = &q->hit[i];
                if (memcmp(&t[i], &h->t, 4) || prim[i] != h->prim ||
                    (h->prim != KDRT_INVALID_ID && (memcmp(&u[i], &h->u, 4) || memcmp(&v[i], &h->v, 4))) ||
                    occ[i] != q->occluded[i])
                    __atomic_add_fetch(&q->mismatches, 1, __ATOMIC_RELAXED);
            }
            continue;
        }
        for (size_t k = 0; k < q->n; k++) {
            size_t i = (k + (size_t)q->offset) % q->n;
            kdrt_ray ray;
            memcpy(ray.org, q->org + 3 * i, sizeof ray.org);
            memcpy(ray.dir, q->dir + 3 * i, sizeof ray.dir);
            ray.tnear = 0.0f;
            ray.tfar = INFINITY;
            kdrt_hit h;
            int32_t o = -1;
            if (kdrt_tree_intersect(q->tree, &ray, &h) != KDRT_OK) abort();
            if (kdrt_tree_occluded(q->tree, &ray, &o) != KDRT_OK) abort();
            if (memcmp(&h, &q->hit[i], sizeof h) != 0 || (uint8_t)o != q->occluded[i])
                __atomic_add_fetch(&q->mismatches, 1, __ATOMIC_RELAXED);
        }
    }
    free(t);
    free(u);
    free(v);
    free(prim);
    free(occ);
    return NULL;
}

typedef struct render_loop {
    const kdrt_tree *tree;
    const kdrt_camera *camera;
    int stop;
    int frames;
    float *rgb;
} render_loop;

static void *render_thread(void *arg)
{
    render_loop *r = arg;
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    o.threads = 1;
    while (!__atomic_load_n(&r->stop, __ATOMIC_ACQUIRE)) {
        if (kdrt_render(r->tree, r->camera, &o, r->rgb, NULL) != KDRT_OK) abort();
        r->frames++;
    }
    return NULL;
}

static void test_concurrent_queries(void **state)
{
    (void)state;
    kdrt_tree *t = load_tree("stanford-bunny.obj", 0);
    if (!t) skip();
    kdrt_scene_info info;
    assert_int_equal(kdrt_scene_get_info(kdrt_tree_scene(t), &info), KDRT_OK);
    const size_t n = 20000;
    float *org = malloc(n * 3 * sizeof(float)), *dir = malloc(n * 3 * sizeof(float));
    kdrt_hit *hit = malloc(n * sizeof *hit);
    uint8_t *occ = malloc(n);
    assert_true(org && dir && hit && occ);
    float c[3], ext = 0;
    for (int k = 0; k < 3; k++) {
        c[k] = 0.5f * (info.bounds_min[k] + info.bounds_max[k]);
        if (info.bounds_max[k] - info.bounds_min[k] > ext) ext = info.bounds_max[k] - info.bounds_min[k];
    }
    for (size_t i = 0; i < n; i++) {
        /* from a random point on a box twice the scene's size towards a random point inside */
        for (int k = 0; k < 3; k++) {
            org[3 * i + k] = c[k] + ext * (2.0f * rng_unit() - 1.0f);
            float target = info.bounds_min[k] + (info.bounds_max[k] - info.bounds_min[k]) * rng_unit();
            dir[3 * i + k] = target - org[3 * i + k];
        }
        kdrt_ray ray;
        memcpy(ray.org, org + 3 * i, sizeof ray.org);
        memcpy(ray.dir, dir + 3 * i, sizeof ray.dir);
        ray.tnear = 0;
        ray.tfar = INFINITY;
        assert_int_equal(kdrt_tree_intersect(t, &ray, &hit[i]), KDRT_OK);
        int32_t o;
        assert_int_equal(kdrt_tree_occluded(t, &ray, &o), KDRT_OK);
        occ[i] = (uint8_t)o;
    }
    size_t hits = 0;
    for (size_t i = 0; i < n; i++) hits += hit[i].prim != KDRT_INVALID_ID;
    assert_true(hits > n / 10);

    kdrt_camera *cam = fitted_camera(t, 96, 96);
    render_loop rl = {t, cam, 0, 0, malloc(96 * 96 * 3 * sizeof(float))};
    assert_non_null(rl.rgb);
    pthread_t rth, qth[4];
    assert_int_equal(pthread_create(&rth, NULL, render_thread, &rl), 0);
    query_set q[4];
    for (int i = 0; i < 4; i++) {
        q[i] = (query_set){t, n, org, dir, hit, occ, 0, 3, i == 3, (int)(i * n / 4)};
        assert_int_equal(pthread_create(&qth[i], NULL, query_thread, &q[i]), 0);
    }
    for (int i = 0; i < 4; i++) assert_int_equal(pthread_join(qth[i], NULL), 0);
    __atomic_store_n(&rl.stop, 1, __ATOMIC_RELEASE);
    assert_int_equal(pthread_join(rth, NULL), 0);
    /* the render ran at least once alongside (the loop checks the flag only between frames) */
    assert_true(rl.frames >= 1);
    int mismatches = 0;
    for (int i = 0; i < 4; i++) mismatches += q[i].mismatches;
    print_message("4 query threads x 3 rounds x %zu rays (%zu hits) beside %d renders: %d mismatches\n",
                  n, hits, rl.frames, mismatches);
    assert_int_equal(mismatches, 0);
    /* and the render made meanwhile equals a render made alone */
    float *alone = malloc(96 * 96 * 3 * sizeof(float));
    assert_non_null(alone);
    kdrt_render_options ro;
    kdrt_render_options_init(&ro);
    ro.threads = 1;
    assert_int_equal(kdrt_render(t, cam, &ro, alone, NULL), KDRT_OK);
    assert_memory_equal(alone, rl.rgb, 96 * 96 * 3 * sizeof(float));
    free(alone);
    free(rl.rgb);
    kdrt_camera_release(cam);
    free(org);
    free(dir);
    free(hit);
    free(occ);
    kdrt_tree_release(t);
}

/* ---- determinism over thread counts on a shared scene with materials ---- */

static uint8_t *read_all(const char *path, size_t *size)
{
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    uint8_t *d = malloc((size_t)n + 1);
    assert_non_null(d);
    assert_int_equal(fread(d, 1, (size_t)n, f), (size_t)n);
    fclose(f);
    *size = (size_t)n;
    return d;
}

static void test_determinism_threads(void **state)
{
    (void)state;
    const int threads[] = {1, 2, 4};
    uint8_t *file0 = NULL;
    size_t size0 = 0;
    const uint32_t w = 80, h = 60;
    const size_t bytes = (size_t)w * h * 3 * sizeof(float);
    float *img0 = malloc(bytes), *img = malloc(bytes), *jimg = malloc(bytes);
    assert_true(img0 && img && jimg);
    for (int i = 0; i < 3; i++) {
        kdrt_tree *t = load_tree("cornell-box/CornellBox-Original.obj", threads[i]);
        if (!t) {   /* no shared scenes: skip without leaking the buffers */
            free(img0);
            free(img);
            free(jimg);
            free(file0);
            skip();
        }
        char path[600];
        snprintf(path, sizeof path, "%s/det-%d.kdtree", kdrt_test_tmpdir(), threads[i]);
        assert_int_equal(kdrt_tree_save(t, path), KDRT_OK);
        size_t size;
        uint8_t *d = read_all(path, &size);
        kdrt_camera *cam = fitted_camera(t, w, h);
        kdrt_job_options o;
        kdrt_job_options_init(&o);
        o.render.threads = threads[i];
        o.render.aa_mode = KDRT_AA_ADAPTIVE;
        assert_int_equal(kdrt_render(t, cam, &o.render, img, NULL), KDRT_OK);
        kdrt_job *job = NULL;
        assert_int_equal(kdrt_job_start(t, cam, &o, NULL, NULL, &job), KDRT_OK);
        assert_int_equal(kdrt_job_wait(job), KDRT_OK);
        assert_int_equal(kdrt_job_copy_image(job, jimg, NULL, NULL), KDRT_OK);
        kdrt_job_destroy(job);
        assert_memory_equal(jimg, img, bytes);
        if (i == 0) {
            file0 = d;
            size0 = size;
            memcpy(img0, img, bytes);
        } else {
            assert_int_equal(size, size0);
            if (memcmp(d, file0, size) != 0) fail_msg(".kdtree differs with %d threads", threads[i]);
            if (memcmp(img, img0, bytes) != 0) fail_msg("image differs with %d threads", threads[i]);
            free(d);
        }
        kdrt_camera_release(cam);
        kdrt_tree_release(t);
    }
    free(file0);
    free(img0);
    free(img);
    free(jimg);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_determinism_threads),
        cmocka_unit_test(test_concurrent_queries),
        cmocka_unit_test(test_job_cycles),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
