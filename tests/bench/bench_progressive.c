/* bench_progressive.c - progressive render jobs against one-shot kdrt_render() (OpenMP).
 *
 * For each scene and thread count: the time to the first interpolated image and to each level
 * (median of --runs jobs), the one-shot render time of the same frame, each level's load
 * balance (busiest / mean tracing time of the worker threads), the accuracy of each level's
 * interpolated image against the full-quality image (mean absolute error and PSNR on colours
 * clamped to [0, 1], bilinear and the thesis's weights), and the camera-change latency: the
 * time from a kdrt_job_restart() call with a moved camera, made at a random moment of a running
 * frame, until the new frame's coarse image is reported (median and p99 of --changes samples).
 * Targets (issue 6): first image <= 5 ms at 512x512, full quality <= 1.10 x one-shot, latency
 * <= 10 ms on the showcase scene. Beside the ratio it prints an estimate of it for a job without
 * overheads (bound_of): the CPU time the job would take if each level cost what a one-shot
 * render of its ray spacing costs per pixel.
 *
 * On a shared, loaded machine wall-clock times mostly measure preemption, so the full frame is
 * also compared in CPU time: getrusage(RUSAGE_SELF) around kdrt_render() and around a job's
 * start .. wait (without a callback, and with a callback that only receives the images, which
 * makes the job interpolate every level), and per level the workers' thread CPU time
 * (kdrt_job_level.busy_*). Minimum over the runs ("best") and median are printed; the load
 * average at the start of each scene is recorded.
 *
 * usage: bench_progressive [--size WxH] [--threads 1,2] [--runs N] [--changes N] [--quick]
 *                          [--json] [--frame job|oneshot [--grid N]] [SCENE ...]
 * Scenes by default: bunny, showcase, dragon-1600k from $KDRT_SCENES or ../shared/scenes.
 * --quick: 256x256, bunny and showcase, 2 runs, 15 changes, as bench/run.py --quick uses it.
 * --frame: one frame only (a job frame, from grid spacing N if given, or a one-shot render) on
 * the first thread count, for valgrind (one_frame).
 * Run from the build directory, e.g. ./tests/bench/bench_progressive --json > progressive.json */
#include "kdrt.h"
#include "bench_common.h"

#include <math.h>
#include <pthread.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* CPU seconds of the whole process (all threads, user + system). */
static double cpu_now(void)
{
    struct rusage u;
    getrusage(RUSAGE_SELF, &u);
    return (double)u.ru_utime.tv_sec + (double)u.ru_stime.tv_sec +
           1e-6 * (double)(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

static double load_average(void)
{
    double l = -1.0;
    FILE *f = fopen("/proc/loadavg", "r");
    if (f) {
        if (fscanf(f, "%lf", &l) != 1) l = -1.0;
        fclose(f);
    }
    return l;
}

/* After a parallel region libgomp's idle threads spin before they sleep (GOMP_SPINCOUNT,
 * about 15 ms of a core here when OMP_WAIT_POLICY is unset): a job started at once shares the
 * two cores with them, and its frame took up to 1.6x as long, with the spinning counted in its
 * CPU time. The job would never meet them in a viewer, which runs only jobs; so the one-shot
 * render gets its time, then the pool goes idle before the job is timed. */
static void omp_idle(void)
{
    struct timespec ts = {0, 50 * 1000 * 1000};
    nanosleep(&ts, NULL);
}

static int noop_cb(void *user, const kdrt_job_progress *p)
{
    (void)user;
    (void)p;
    return 0;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

static double quantile(double *v, int n, double q)
{
    qsort(v, (size_t)n, sizeof *v, cmp_double);
    int i = (int)ceil(q * n) - 1;
    return v[i < 0 ? 0 : i >= n ? n - 1 : i];
}

/* ---- accuracy ---- */

static double clamp01(float x)
{
    return x > 0.0f ? (x < 1.0f ? x : 1.0) : 0.0;
}

static void error_of(const float *a, const float *ref, size_t n, double *mae, double *psnr)
{
    double abs_sum = 0.0, sq = 0.0;
    for (size_t i = 0; i < n; i++) {
        double d = clamp01(a[i]) - clamp01(ref[i]);
        abs_sum += fabs(d);
        sq += d * d;
    }
    *mae = abs_sum / (double)n;
    double mse = sq / (double)n;
    *psnr = mse > 0.0 ? 10.0 * log10(1.0 / mse) : INFINITY;
}

/* ---- callbacks ---- */

typedef struct capture {
    uint32_t count;
    uint32_t spacing[KDRT_JOB_MAX_LEVELS];
    uint64_t rays[KDRT_JOB_MAX_LEVELS];      /* cumulative at each report */
    float *images[KDRT_JOB_MAX_LEVELS];
} capture;

static int capture_cb(void *user, const kdrt_job_progress *p)
{
    capture *c = user;
    if (c->count >= KDRT_JOB_MAX_LEVELS) return 0;
    size_t n = (size_t)p->width * p->height * 3;
    c->images[c->count] = malloc(n * sizeof(float));
    if (c->images[c->count]) memcpy(c->images[c->count], p->rgb, n * sizeof(float));
    c->rays[c->count] = p->rays;
    c->spacing[c->count++] = p->spacing;
    return 0;
}

/* Camera-change latency: the callback stamps the time of each frame's first report. */
typedef struct latency {
    pthread_mutex_t mu;
    uint32_t frame;          /* frame whose first report is awaited */
    double t_first;          /* time of that report, 0 until it came */
    double in_frame;         /* its progress->seconds: since the new frame was launched */
} latency;

static int latency_cb(void *user, const kdrt_job_progress *p)
{
    latency *l = user;
    double t = now();
    pthread_mutex_lock(&l->mu);
    if (p->frame == l->frame && l->t_first == 0.0) {
        l->t_first = t;
        l->in_frame = p->seconds;
    }
    pthread_mutex_unlock(&l->mu);
    return 0;
}

/* ---- one scene ---- */

typedef struct result {
    int threads;
    double oneshot;                       /* median seconds */
    double oneshot_best, full_best;       /* minimum seconds: the least disturbed runs */
    double cpu_oneshot, cpu_job, cpu_job_cb;             /* process CPU seconds, median */
    double cpu_oneshot_best, cpu_job_best, cpu_job_cb_best;   /* and minimum */
    double load;                          /* 1-minute load average at the start */
    uint32_t levels;
    uint32_t spacing[KDRT_JOB_MAX_LEVELS];
    uint64_t pixels[KDRT_JOB_MAX_LEVELS];
    double level_time[KDRT_JOB_MAX_LEVELS];   /* median seconds to the level's image */
    double level_cpu[KDRT_JOB_MAX_LEVELS];    /* min over runs of the workers' CPU seconds */
    uint64_t rays[KDRT_JOB_MAX_LEVELS];       /* rays traced in the level */
    double balance[KDRT_JOB_MAX_LEVELS];      /* median busy max / mean */
    double mae[2][KDRT_JOB_MAX_LEVELS], psnr[2][KDRT_JOB_MAX_LEVELS];
    double lat_median, lat_p99, lat_max;
    double lat_restart_median, lat_restart_p99;   /* of the kdrt_job_restart() call alone */
    double lat_frame_median, lat_frame_p99;       /* launch -> first report (progress->seconds) */
    int lat_samples;
    double bound_ns[KDRT_JOB_MAX_LEVELS];     /* one-shot CPU ns per pixel at the level's spacing */
    double bound;                             /* overhead-free job / one-shot (see bound_of) */
} result;

static kdrt_status load(const char *path, kdrt_tree **tree, double *seconds)
{
    double t0 = now();
    size_t n = strlen(path);
    kdrt_status s;
    if (n > 7 && !strcmp(path + n - 7, ".kdtree")) {
        s = kdrt_tree_load(path, tree);
    } else {
        kdrt_scene *scene = NULL;
        s = kdrt_scene_load(path, NULL, &scene);
        if (s == KDRT_OK) s = kdrt_tree_build(scene, NULL, tree);
        kdrt_scene_release(scene);
    }
    *seconds = now() - t0;
    return s;
}

static int run_scene(kdrt_tree *tree, kdrt_camera *cam, int threads, int runs, int changes, result *r)
{
    uint32_t w, h;
    kdrt_camera_get_lens(cam, NULL, &w, &h);
    size_t n = (size_t)w * h * 3;
    memset(r, 0, sizeof *r);
    r->threads = threads;
    kdrt_job_options o;
    kdrt_job_options_init(&o);
    o.render.threads = threads;
    float *ref = malloc(n * sizeof(float));
    if (!ref) return 1;

    /* One-shot OpenMP renders and progressive jobs (no callback: level times and balance from
     * the stats), interleaved so that a change of machine load affects both alike. */
    double t[64], c1[64], c2[64], c3[64];
    if (runs > 64) runs = 64;
    r->load = load_average();
    double lt[KDRT_JOB_MAX_LEVELS][64], bal[KDRT_JOB_MAX_LEVELS][64];
    /* Steady state, as in an interactive viewer: one job per variant, a first frame to warm it
     * (threads started, buffers allocated and touched), then each run a kdrt_job_restart(). */
    kdrt_job *job = NULL, *job_cb = NULL;
    if (kdrt_job_start(tree, cam, &o, NULL, NULL, &job) != KDRT_OK || kdrt_job_wait(job) != KDRT_OK)
        return 1;
    if (kdrt_job_start(tree, cam, &o, noop_cb, NULL, &job_cb) != KDRT_OK || kdrt_job_wait(job_cb) != KDRT_OK)
        return 1;
    for (int i = 0; i < runs; i++) {
        kdrt_render_stats rst;
        double c0 = cpu_now();
        if (kdrt_render(tree, cam, &o.render, ref, &rst) != KDRT_OK) return 1;
        c1[i] = cpu_now() - c0;
        t[i] = rst.seconds;
        omp_idle();
        c0 = cpu_now();
        if (kdrt_job_restart(job, cam, NULL) != KDRT_OK) return 1;
        if (kdrt_job_wait(job) != KDRT_OK) return 1;
        c2[i] = cpu_now() - c0;
        kdrt_job_stats st;
        kdrt_job_get_stats(job, &st);
        r->levels = st.level_count;
        for (uint32_t l = 0; l < st.level_count; l++) {
            r->spacing[l] = st.levels[l].spacing;
            r->pixels[l] = st.levels[l].pixels;
            lt[l][i] = st.levels[l].seconds;
            bal[l][i] = st.levels[l].busy_mean > 0 ? st.levels[l].busy_max / st.levels[l].busy_mean : 1.0;
            double cpu = st.levels[l].busy_mean * st.threads;
            if (i == 0 || cpu < r->level_cpu[l]) r->level_cpu[l] = cpu;
        }
        /* with a callback: every level is interpolated */
        c0 = cpu_now();
        if (kdrt_job_restart(job_cb, cam, NULL) != KDRT_OK) return 1;
        if (kdrt_job_wait(job_cb) != KDRT_OK) return 1;
        c3[i] = cpu_now() - c0;
    }
    kdrt_job_destroy(job);
    kdrt_job_destroy(job_cb);
    r->oneshot = quantile(t, runs, 0.5);
    r->oneshot_best = quantile(t, runs, 0.0);
    r->cpu_oneshot = quantile(c1, runs, 0.5);
    r->cpu_oneshot_best = quantile(c1, runs, 0.0);
    r->cpu_job = quantile(c2, runs, 0.5);
    r->cpu_job_best = quantile(c2, runs, 0.0);
    r->cpu_job_cb = quantile(c3, runs, 0.5);
    r->cpu_job_cb_best = quantile(c3, runs, 0.0);
    for (uint32_t l = 0; l < r->levels; l++) {
        r->level_time[l] = quantile(lt[l], runs, 0.5);
        r->balance[l] = quantile(bal[l], runs, 0.5);
    }
    r->full_best = quantile(lt[r->levels - 1], runs, 0.0);

    /* Accuracy of each level's interpolated image, both interpolations. */
    for (int m = 0; m < 2; m++) {
        capture c;
        memset(&c, 0, sizeof c);
        o.interpolation = m;
        job = NULL;
        if (kdrt_job_start(tree, cam, &o, capture_cb, &c, &job) != KDRT_OK) return 1;
        kdrt_job_wait(job);
        kdrt_job_destroy(job);
        for (uint32_t l = 0; l < c.count; l++) {
            if (m == 0) r->rays[l] = c.rays[l] - (l ? c.rays[l - 1] : 0);
            if (c.images[l]) error_of(c.images[l], ref, n, &r->mae[m][l], &r->psnr[m][l]);
            free(c.images[l]);
        }
    }
    o.interpolation = KDRT_INTERP_BILINEAR;

    /* Camera-change latency: restart at a random moment of a running frame. */
    if (changes > 0) {
        latency lat;
        pthread_mutex_init(&lat.mu, NULL);
        lat.frame = 1;
        lat.t_first = 0.0;
        job = NULL;
        if (kdrt_job_start(tree, cam, &o, latency_cb, &lat, &job) != KDRT_OK) return 1;
        double *samples = malloc(3 * (size_t)changes * sizeof *samples);
        double *restart = samples + changes, *in_frame = samples + 2 * changes;
        kdrt_camera *moving = kdrt_bench_fit_camera(tree, w, h);
        uint64_t rng = 88172645463325252ull;
        double frame_time = r->level_time[r->levels - 1];
        int got = 0;
        for (int i = 0; i < changes; i++) {
            rng ^= rng << 13; rng ^= rng >> 7; rng ^= rng << 17;
            double wait = frame_time * (double)(rng % 1000) / 1000.0;
            struct timespec ts = {(time_t)wait, (long)((wait - floor(wait)) * 1e9)};
            nanosleep(&ts, NULL);
            kdrt_camera_orbit(moving, NULL, KDRT_DIRECTION_LEFT, 2.0f);
            pthread_mutex_lock(&lat.mu);
            lat.frame = (uint32_t)i + 2;
            lat.t_first = 0.0;
            pthread_mutex_unlock(&lat.mu);
            double t0 = now();
            if (kdrt_job_restart(job, moving, NULL) != KDRT_OK) break;
            double t_back = now();
            for (;;) {
                pthread_mutex_lock(&lat.mu);
                double t1 = lat.t_first, f1 = lat.in_frame;
                pthread_mutex_unlock(&lat.mu);
                if (t1 > 0.0) {
                    restart[got] = t_back - t0;
                    in_frame[got] = f1;
                    samples[got++] = t1 - t0;
                    break;
                }
                struct timespec p = {0, 20000};
                nanosleep(&p, NULL);
            }
        }
        kdrt_job_destroy(job);
        kdrt_camera_release(moving);
        if (got) {
            r->lat_samples = got;
            r->lat_max = quantile(samples, got, 1.0);
            r->lat_p99 = quantile(samples, got, 0.99);
            r->lat_median = quantile(samples, got, 0.5);
            r->lat_restart_median = quantile(restart, got, 0.5);
            r->lat_restart_p99 = quantile(restart, got, 0.99);
            r->lat_frame_median = quantile(in_frame, got, 0.5);
            r->lat_frame_p99 = quantile(in_frame, got, 0.99);
        }
        free(samples);
        pthread_mutex_destroy(&lat.mu);
    }
    free(ref);
    return 0;
}

/* best CPU seconds of `runs` one-thread one-shot renders of the view at lw x lh */
static int oneshot_cpu(kdrt_tree *tree, uint32_t lw, uint32_t lh, int runs, double *best)
{
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    o.threads = 1;
    kdrt_camera *cam = kdrt_bench_fit_camera(tree, lw, lh);
    float *img = malloc((size_t)lw * lh * 3 * sizeof(float));
    *best = INFINITY;
    for (int i = 0; cam && img && i < runs; i++) {
        double c0 = cpu_now();
        if (kdrt_render(tree, cam, &o, img, NULL) != KDRT_OK) break;
        double c = cpu_now() - c0;
        *best = c < *best ? c : *best;
    }
    free(img);
    kdrt_camera_release(cam);
    return isfinite(*best) ? 0 : 1;
}

/* What the job's CPU time would be, against the one-shot's, without any overhead of its own:
 * each level's pixels at the CPU cost per pixel of a one-shot kdrt_render() (one thread, the
 * same view) of the image whose pixels are as far apart as the level's, ceil(w / s) x
 * ceil(h / s), less the cost of a 1 x 1 render (the per-frame set-up, which would otherwise
 * dominate the small images). Rays farther apart share less of the tree and of each packet's
 * walk, so sparse levels cost more per pixel than the full image does: the estimate is above 1
 * for scenes whose cost is in the tree walk. Best of `runs` per size. */
static int bound_of(kdrt_tree *tree, uint32_t w, uint32_t h, int runs, result *r)
{
    double fixed, total = 0.0, full = 0.0;
    if (oneshot_cpu(tree, 1, 1, runs, &fixed) != 0) return 1;
    for (uint32_t l = 0; l < r->levels; l++) {
        uint32_t s = r->spacing[l], lw = (w + s - 1) / s, lh = (h + s - 1) / s;
        double best;
        if (oneshot_cpu(tree, lw, lh, runs, &best) != 0) return 1;
        best = best > fixed ? best - fixed : 0.0;
        r->bound_ns[l] = best / ((double)lw * lh) * 1e9;
        total += (double)r->pixels[l] * r->bound_ns[l];
        if (s == 1) full = (double)w * h * r->bound_ns[l];
    }
    r->bound = full > 0.0 ? total / full : NAN;
    return 0;
}

static void print_table(const char *name, uint32_t w, uint32_t h, const result *r)
{
    printf("\n%s, %ux%u, %d thread%s (load average %.2f): one-shot kdrt_render %.1f ms wall, %.1f ms CPU\n",
           name, w, h, r->threads, r->threads == 1 ? "" : "s", r->load, r->oneshot * 1e3, r->cpu_oneshot * 1e3);
    printf("  level spacing   pixels     rays    time ms  x one-shot  CPU ms  CPU ns/px  one-shot ns/px  balance   MAE bilin  PSNR bilin   MAE thesis  PSNR thesis\n");
    for (uint32_t l = 0; l < r->levels; l++)
        printf("  %5u %7u %8llu %8llu %10.2f %11.3f %7.2f %10.0f %15.0f %8.3f %11.5f %11.2f %12.5f %12.2f\n", l,
               r->spacing[l], (unsigned long long)r->pixels[l], (unsigned long long)r->rays[l],
               r->level_time[l] * 1e3, r->level_time[l] / r->oneshot, r->level_cpu[l] * 1e3,
               r->pixels[l] ? r->level_cpu[l] * 1e9 / (double)r->pixels[l] : 0.0, r->bound_ns[l],
               r->balance[l], r->mae[0][l], r->psnr[0][l], r->mae[1][l], r->psnr[1][l]);
    printf("  overhead-free estimate (each level's pixels at the CPU cost per pixel of a one-shot render "
           "with its ray spacing, column one-shot ns/px): %.3f x one-shot\n", r->bound);
    printf("  CPU time, process (getrusage), best / median of runs: one-shot %.1f / %.1f ms, job %.1f / %.1f ms "
           "= %.3f / %.3f x, job with a callback (all levels interpolated) %.1f / %.1f ms = %.3f / %.3f x\n",
           r->cpu_oneshot_best * 1e3, r->cpu_oneshot * 1e3, r->cpu_job_best * 1e3, r->cpu_job * 1e3,
           r->cpu_job_best / r->cpu_oneshot_best, r->cpu_job / r->cpu_oneshot, r->cpu_job_cb_best * 1e3,
           r->cpu_job_cb * 1e3, r->cpu_job_cb_best / r->cpu_oneshot_best, r->cpu_job_cb / r->cpu_oneshot);
    printf("  first image %.2f ms (target 5), full quality %.3f x one-shot (target 1.10); best runs: "
           "%.1f ms vs %.1f ms = %.3f x\n",
           r->level_time[0] * 1e3, r->level_time[r->levels - 1] / r->oneshot, r->full_best * 1e3,
           r->oneshot_best * 1e3, r->full_best / r->oneshot_best);
    if (r->lat_samples)
        printf("  camera change -> new coarse image: median %.2f ms, p99 %.2f ms, max %.2f ms (%d changes); "
               "of which the restart call median %.2f p99 %.2f ms, launch -> report median %.2f p99 %.2f ms\n",
               r->lat_median * 1e3, r->lat_p99 * 1e3, r->lat_max * 1e3, r->lat_samples,
               r->lat_restart_median * 1e3, r->lat_restart_p99 * 1e3, r->lat_frame_median * 1e3,
               r->lat_frame_p99 * 1e3);
}

static void json_num(double x)
{
    if (isfinite(x)) printf("%.6g", x);
    else printf("null");
}

static void print_json(const char *name, uint32_t w, uint32_t h, double load_s, const result *r, bool first)
{
    printf("%s  {\"scene\": \"%s\", \"width\": %u, \"height\": %u, \"load_seconds\": %.3f, \"threads\": %d, "
           "\"oneshot_seconds\": %.6f, \"first_image_seconds\": %.6f, \"full_quality_seconds\": %.6f, "
           "\"full_over_oneshot\": %.4f, \"oneshot_best_seconds\": %.6f, \"full_quality_best_seconds\": %.6f, "
           "\"load_average\": %.2f, \"oneshot_cpu_seconds\": %.6f, \"oneshot_cpu_best_seconds\": %.6f, "
           "\"full_quality_cpu_seconds\": %.6f, \"full_quality_cpu_best_seconds\": %.6f, "
           "\"full_quality_callback_cpu_seconds\": %.6f, \"full_quality_callback_cpu_best_seconds\": %.6f, "
           "\"full_over_oneshot_cpu\": %.4f, \"full_over_oneshot_cpu_best\": %.4f, "
           "\"full_callback_over_oneshot_cpu_best\": %.4f, \"full_over_oneshot_bound\": %.4f, "
           "\"latency\": {\"samples\": %d, \"median_seconds\": %.6f, "
           "\"p99_seconds\": %.6f, \"max_seconds\": %.6f, \"restart_call_median_seconds\": %.6f, "
           "\"restart_call_p99_seconds\": %.6f, \"launch_to_report_median_seconds\": %.6f, "
           "\"launch_to_report_p99_seconds\": %.6f}, \"levels\": [",
           first ? "" : ",\n", name, w, h, load_s, r->threads, r->oneshot, r->level_time[0],
           r->level_time[r->levels - 1], r->level_time[r->levels - 1] / r->oneshot, r->oneshot_best, r->full_best,
           r->load, r->cpu_oneshot, r->cpu_oneshot_best, r->cpu_job, r->cpu_job_best, r->cpu_job_cb,
           r->cpu_job_cb_best, r->cpu_job / r->cpu_oneshot, r->cpu_job_best / r->cpu_oneshot_best,
           r->cpu_job_cb_best / r->cpu_oneshot_best, r->bound, r->lat_samples,
           r->lat_median, r->lat_p99, r->lat_max, r->lat_restart_median, r->lat_restart_p99,
           r->lat_frame_median, r->lat_frame_p99);
    for (uint32_t l = 0; l < r->levels; l++) {
        printf("%s{\"level\": %u, \"spacing\": %u, \"pixels\": %llu, \"rays\": %llu, \"seconds\": %.6f, "
               "\"cpu_seconds\": %.6f, \"oneshot_cpu_ns_per_pixel\": %.2f, \"balance\": %.4f, \"mae_bilinear\": ",
               l ? ", " : "", l, r->spacing[l], (unsigned long long)r->pixels[l], (unsigned long long)r->rays[l],
               r->level_time[l], r->level_cpu[l], r->bound_ns[l], r->balance[l]);
        json_num(r->mae[0][l]);
        printf(", \"psnr_bilinear\": ");
        json_num(r->psnr[0][l]);
        printf(", \"mae_thesis\": ");
        json_num(r->mae[1][l]);
        printf(", \"psnr_thesis\": ");
        json_num(r->psnr[1][l]);
        printf("}");
    }
    printf("]}");
}

/* --frame: one frame of the view on the first thread count, for valgrind. With callgrind's
 * --collect-atstart=no --toggle-collect=worker_main (job) or --toggle-collect=kdrt_render
 * (one-shot) only the frame is counted, not the load and the build (docs/progressive-cost.md). */
static int one_frame(kdrt_tree *tree, kdrt_camera *cam, bool job_mode, int threads, uint32_t grid)
{
    uint32_t w, h;
    kdrt_camera_get_lens(cam, NULL, &w, &h);
    kdrt_job_options o;
    kdrt_job_options_init(&o);
    o.render.threads = threads;
    if (grid) o.grid_spacing = grid;
    if (job_mode) {
        kdrt_job *job = NULL;
        kdrt_job_stats st;
        int rc = kdrt_job_start(tree, cam, &o, NULL, NULL, &job) != KDRT_OK || kdrt_job_wait(job) != KDRT_OK ||
                 kdrt_job_get_stats(job, &st) != KDRT_OK;
        if (!rc)
            printf("job frame: %u levels, %llu pixels traced, %llu primary rays\n", st.level_count,
                   (unsigned long long)st.pixels_traced, (unsigned long long)st.render.primary_rays);
        kdrt_job_destroy(job);
        return rc;
    }
    float *img = malloc((size_t)w * h * 3 * sizeof(float));
    kdrt_render_stats rs;
    int rc = !img || kdrt_render(tree, cam, &o.render, img, &rs) != KDRT_OK;
    if (!rc) printf("one-shot frame: %llu primary rays\n", (unsigned long long)rs.primary_rays);
    free(img);
    return rc;
}

int main(int argc, char **argv)
{
    uint32_t w = 512, h = 512;
    int thread_list[8] = {1, 2}, nthreads = 2, runs = 3, changes = 50;
    bool json = false, quick = false;
    const char *frame = NULL;   /* --frame job|oneshot */
    uint32_t grid = 0;
    const char *scenes[32];
    int nscenes = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--json")) json = true;
        else if (!strcmp(argv[i], "--quick")) {
            quick = true;
            w = h = 256;
            runs = 2;
            changes = 15;
        }
        else if (!strcmp(argv[i], "--size") && i + 1 < argc) {
            if (sscanf(argv[++i], "%ux%u", &w, &h) != 2) return 1;
        } else if (!strcmp(argv[i], "--runs") && i + 1 < argc) runs = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--changes") && i + 1 < argc) changes = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--frame") && i + 1 < argc &&
                 (!strcmp(argv[i + 1], "job") || !strcmp(argv[i + 1], "oneshot"))) frame = argv[++i];
        else if (!strcmp(argv[i], "--grid") && i + 1 < argc) grid = (uint32_t)strtoul(argv[++i], NULL, 10);
        else if (!strcmp(argv[i], "--threads") && i + 1 < argc) {
            nthreads = 0;
            for (char *tok = strtok(argv[++i], ","); tok && nthreads < 8; tok = strtok(NULL, ","))
                thread_list[nthreads++] = atoi(tok);
        } else if (argv[i][0] == '-') {
            fprintf(stderr, "usage: bench_progressive [--size WxH] [--threads 1,2] [--runs N] "
                            "[--changes N] [--quick] [--json] [--frame job|oneshot [--grid N]] [SCENE ...]\n");
            return 1;
        } else if (nscenes < 32) scenes[nscenes++] = argv[i];
    }
    if (runs < 1) runs = 1;
    static char defaults[3][4096];
    if (nscenes == 0) {
        const char *dir = getenv("KDRT_SCENES");
        if (!dir) dir = "../shared/scenes";
        if (access(dir, F_OK) != 0) dir = "../../shared/scenes";
        const char *names[3] = {"stanford-bunny.obj", "showcase/showcase.obj.gz", "dragon-1600k.obj.gz"};
        for (int i = 0; i < (quick ? 2 : 3); i++) {
            snprintf(defaults[i], sizeof defaults[i], "%s/%s", dir, names[i]);
            scenes[nscenes++] = defaults[i];
        }
    }
    if (json) printf("{\"benchmark\": \"progressive\", \"results\": [\n");
    bool first = true;
    for (int s = 0; s < nscenes; s++) {
        kdrt_tree *tree = NULL;
        double load_s;
        if (load(scenes[s], &tree, &load_s) != KDRT_OK) {
            fprintf(stderr, "bench_progressive: %s: %s (skipped)\n", scenes[s], kdrt_last_error());
            continue;
        }
        const char *name = strrchr(scenes[s], '/');
        name = name ? name + 1 : scenes[s];
        kdrt_camera *cam = kdrt_bench_fit_camera(tree, w, h);
        if (frame) {
            int rc = !cam || one_frame(tree, cam, !strcmp(frame, "job"), thread_list[0], grid);
            if (rc) fprintf(stderr, "bench_progressive: %s: %s\n", name, kdrt_last_error());
            kdrt_camera_release(cam);
            kdrt_tree_release(tree);
            if (rc) return 1;
            continue;
        }
        if (!json) printf("\n== %s (loaded and built in %.1f s)\n", name, load_s);
        result b;   /* the overhead-free estimate: measured once per scene, on the first thread count's levels */
        memset(&b, 0, sizeof b);
        b.bound = NAN;
        bool have_bound = false;
        for (int t = 0; t < nthreads; t++) {
            result r;
            if (run_scene(tree, cam, thread_list[t], runs, changes, &r) != 0) {
                fprintf(stderr, "bench_progressive: %s: %s\n", name, kdrt_last_error());
                continue;
            }
            if (!have_bound) {
                b = r;
                if (bound_of(tree, w, h, runs < 5 ? 5 : runs, &b) != 0) {
                    fprintf(stderr, "bench_progressive: %s: %s\n", name, kdrt_last_error());
                    b.bound = NAN;
                }
                have_bound = true;
            }
            memcpy(r.bound_ns, b.bound_ns, sizeof r.bound_ns);
            r.bound = b.bound;
            if (json) print_json(name, w, h, load_s, &r, first);
            else print_table(name, w, h, &r);
            first = false;
            fflush(stdout);
        }
        kdrt_camera_release(cam);
        kdrt_tree_release(tree);
    }
    if (json) printf("\n]}\n");
    return 0;
}
