/* api/job.c - progressive render jobs on a pool of pthreads (kdrt.h, "Progressive render jobs").
 *
 * The thesis ran one scheduler thread, one worker per grid level and a canvas thread, signalling
 * with one condition variable (sec. 2.3, fig. 27-29). Here a fixed pool of T workers runs every
 * phase of a frame together (trace a level, interpolate it, ..., see render/progressive.h),
 * taking pieces of the phase's work items from a shared counter, and meets at a barrier after each
 * phase. The last thread to arrive at a barrier does the serial step while the others are held:
 * it decides for all of them whether the frame goes on (the cancel flag is read there once, so
 * every thread takes the same path through the barriers and none can be left waiting), plans
 * the next phase's pieces from the cost buffer and prepares the report. Worker 0 then calls the
 * callback while the others already trace the next level: a report's image is never written by
 * the phase that follows it (levels trace into the canvas, interpolation writes the image), and
 * worker 0 reaches the next barrier only after its callback returned.
 *
 * Frames: kdrt_job_restart() raises the cancel flag, waits (on done_cv) until every worker has
 * left the frame (active == 0), installs the new camera and bumps the generation; workers wait
 * on work_cv for a generation they have not run. All shared state is read and written under
 * one mutex except the cancel flag (atomic) and the frame buffers, which the barriers order.
 * Only pthreads are used here and in the per-pixel functions called (no OpenMP), so
 * ThreadSanitizer sees every synchronisation.
 *
 * A job without a callback runs no INTERP phases: nobody sees its intermediate images, and
 * kdrt_job_copy_image() of a cancelled frame interpolates the last finished level on demand
 * (the canvas still holds that level's pixels: later levels never re-trace them). */
#include "kdtree/kdtree.h"
#include "kdtree/traverse.h"
#include "render/progressive.h"
#include "render/render.h"

#include <pthread.h>
#include <sched.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define CHECK_ARG(cond, ...) \
    do { if (!(cond)) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, __VA_ARGS__); } while (0)

typedef struct worker {
    struct kdrt_job *job;
    pthread_t thread;
    int index;
    /* Written by the worker during a phase, read in the serial step of the barrier. */
    kdrt__counters counters;
    double busy;
    char pad[64];
} worker;

struct kdrt_job {
    pthread_mutex_t mu;
    pthread_cond_t work_cv, done_cv, barrier_cv;
    int thread_count;
    int threads_started;
    worker *workers;

    kdrt_tree *tree;
    kdrt_job_fn callback;
    void *user;
    kdrt_job_options opt;
    kdrt_camera camera;
    kdrt__render_ctx ctx;
    bool ctx_ready;
    /* What ctx was prepared from (see ctx_current): copies of the scene's lights and materials. */
    kdrt_light *ctx_lights;
    kdrt_material *ctx_materials;
    kdrt_material ctx_default_material;
    size_t ctx_light_count, ctx_material_count;
    bool ctx_headlight;
    kdrt__prog_frame frame;

    /* Frame control (mu). */
    uint64_t generation;
    bool shutdown;
    int active;              /* workers that have not yet left the current frame */
    bool completed;          /* the current frame ran all its phases */
    kdrt_status status;      /* of the last finished frame */
    int32_t cancel;          /* atomic: the current frame should stop */
    double t_start;

    /* Phases and the barrier (mu). */
    kdrt__phase phases[KDRT__MAX_PHASES];
    uint32_t phase_count;
    uint32_t phase;          /* the phase being worked on */
    uint32_t next_piece;     /* atomic */
    int barrier_count;
    bool barrier_poll;       /* threads <= online CPUs: poll at barriers before sleeping */
    uint64_t barrier_generation;
    bool barrier_stop;

    /* Reports: prepared in the serial step, delivered by worker 0. */
    bool report_pending;
    kdrt_job_progress report;
    bool interp_phases;      /* the frame interpolates each level (only with a callback) */
    bool have_image;         /* a report was delivered in this frame */
    const float *last_image; /* its image; NULL: the level last_spacing, interpolated on demand */
    uint32_t last_spacing;
    uint32_t level;          /* levels finished in this frame */
    kdrt_job_stats stats;
};

/* The job whose callback is running on this thread (so that wait/restart/destroy from the
 * callback are refused instead of deadlocking). */
static __thread const kdrt_job *in_callback;


void kdrt_job_options_init(kdrt_job_options *o)
{
    if (!o) return;
    memset(o, 0, sizeof *o);
    kdrt_render_options_init(&o->render);
    o->grid_spacing = 32;
    o->interpolation = KDRT_INTERP_BILINEAR;
    o->pieces_per_thread = 4;
}

/* The render part is checked exactly as kdrt_render() checks it, then the job's own fields. */
static kdrt_status check_options(const char *fn, const kdrt_job_options *j)
{
    kdrt_status s = kdrt__render_check_options(fn, &j->render);
    if (s != KDRT_OK) return s;
    CHECK_ARG(j->grid_spacing >= 1 && j->grid_spacing <= 1024 &&
                  (j->grid_spacing & (j->grid_spacing - 1)) == 0,
              "%s: grid_spacing %u is not a power of two in [1, 1024]", fn, j->grid_spacing);
    CHECK_ARG(j->interpolation == KDRT_INTERP_BILINEAR || j->interpolation == KDRT_INTERP_THESIS,
              "%s: unknown interpolation %d", fn, (int)j->interpolation);
    CHECK_ARG(j->pieces_per_thread >= 1 && j->pieces_per_thread <= 64,
              "%s: pieces_per_thread %u not in [1, 64]", fn, j->pieces_per_thread);
    CHECK_ARG(j->reserved == 0, "%s: reserved must be 0", fn);
    CHECK_ARG(!j->render.progress, "%s: render.progress must be NULL (a job reports through its callback)", fn);
    return KDRT_OK;
}

static uint32_t pieces(const kdrt_job *job)
{
    return (uint32_t)job->thread_count * job->opt.pieces_per_thread;
}

/* ---- the serial step, run by the last thread at a barrier (mu held, others blocked) ---- */

static void serial_step(kdrt_job *job)
{
    const kdrt__phase *p = &job->phases[job->phase];
    kdrt__prog_frame *f = &job->frame;
    kdrt_job_stats *st = &job->stats;
    double now = kdrt__now() - job->t_start;
    kdrt__prog_fold(f, p);

    kdrt__counters sum;
    memset(&sum, 0, sizeof sum);
    double busy_max = 0.0, busy_sum = 0.0;
    for (int i = 0; i < job->thread_count; i++) {
        const worker *w = &job->workers[i];
        sum.primary += w->counters.primary;
        sum.supersample += w->counters.supersample;
        sum.shadow += w->counters.shadow;
        sum.reflection += w->counters.reflection;
        sum.refraction += w->counters.refraction;
        sum.pixels_supersampled += w->counters.pixels_supersampled;
        busy_max = w->busy > busy_max ? w->busy : busy_max;
        busy_sum += w->busy;
        job->workers[i].busy = 0.0;
    }
    uint64_t rays = sum.primary + sum.supersample + sum.shadow + sum.reflection + sum.refraction;
    kdrt_render_stats *rs = &st->render;
    rs->primary_rays = sum.primary;
    rs->supersample_rays = sum.supersample;
    rs->shadow_rays = sum.shadow;
    rs->reflection_rays = sum.reflection;
    rs->refraction_rays = sum.refraction;
    rs->pixels_supersampled = sum.pixels_supersampled;
    rs->seconds = now;
    rs->mrays_per_second = now > 0.0 ? (double)rays / now * 1e-6 : 0.0;

    /* A level's record covers its tracing phases (TRACE; CORNERS + ADAPTIVE for the AA pass) and
     * is closed when its image is ready. */
    if (p->kind == KDRT__PHASE_TRACE || p->kind == KDRT__PHASE_CORNERS || p->kind == KDRT__PHASE_ADAPTIVE) {
        if (job->level < KDRT_JOB_MAX_LEVELS) {
            kdrt_job_level *l = &st->levels[job->level];
            if (p->kind != KDRT__PHASE_ADAPTIVE) {
                memset(l, 0, sizeof *l);
                l->spacing = p->spacing;
            }
            uint64_t before = st->pixels_traced;
            uint64_t traced = 0;
            if (p->kind == KDRT__PHASE_TRACE) {
                for (uint32_t y = 0; y < f->h; y++) traced += f->row_traced[y];
                st->pixels_traced = traced;
                l->pixels = traced - before;
            }
            l->busy_max += busy_max;
            l->busy_mean += busy_sum / job->thread_count;
            l->predicted += p->kind == KDRT__PHASE_TRACE && !p->first ? f->predicted_total : 0.0;
        }
    }
    const float *view = kdrt__prog_view(f, p);
    if (view || (p->kind == KDRT__PHASE_TRACE && !job->interp_phases)) {
        kdrt_job_level *l = &st->levels[job->level < KDRT_JOB_MAX_LEVELS ? job->level : KDRT_JOB_MAX_LEVELS - 1];
        l->seconds = now;
        kdrt_job_progress *r = &job->report;
        r->frame = st->frame;
        r->level = job->level;
        r->spacing = p->kind == KDRT__PHASE_ADAPTIVE ? 0 : p->spacing;
        r->final = job->phase + 1 == job->phase_count;
        r->width = f->w;
        r->height = f->h;
        r->pixels_traced = st->pixels_traced;
        r->rays = rays;
        r->seconds = now;
        r->balance = l->busy_mean > 0.0 ? l->busy_max / l->busy_mean : 1.0;
        r->rgb = view;
        job->report_pending = true;
        job->level++;
        st->level_count = job->level < KDRT_JOB_MAX_LEVELS ? job->level : KDRT_JOB_MAX_LEVELS;
    }
    if (job->phase + 1 < job->phase_count) {
        job->phase++;
        kdrt__prog_plan(f, &job->phases[job->phase], pieces(job), (uint32_t)job->thread_count);
        __atomic_store_n(&job->next_piece, 0, __ATOMIC_RELAXED);
    }
}

/* How long a thread that reached a barrier first polls for the others before it sleeps on
 * barrier_cv: 2 ms, reading the clock and yielding the CPU every 256 polls of a pause each
 * (about 5 us). Phases end close together (the cost buffer balances them), but the last thread
 * to arrive then runs the serial step, and on a virtual machine a thread woken from a condition
 * variable can take a millisecond or more to run again, which the level it wakes for then
 * waits: with a 50 us poll, bench joblev showed whole levels (spacing 32, 8, 4 on bunny, 2
 * threads) traced by one thread while the other was still waking, and the final level starting
 * 7 ms late on one thread. libgomp's barriers spin for the same reason (GOMP_SPINCOUNT). The
 * cost is up to 2 ms of each waiting thread per barrier (a frame has about 11). A job with more
 * threads than online CPUs does not poll at all: its waiting threads would take the CPU from
 * the threads they wait for (a review measured a 4-thread job on 2 CPUs at 70 ms a frame
 * instead of 8 with an unconditional poll). The yield does the same for CPUs busy with other
 * processes. */
#define BARRIER_POLL_SECONDS 2e-3
#define BARRIER_POLLS_PER_CLOCK 256

static inline void cpu_relax(void)
{
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#endif
}

/* Returns true when the frame must stop (the same answer for every thread). */
static bool barrier(kdrt_job *job)
{
    pthread_mutex_lock(&job->mu);
    uint64_t gen = job->barrier_generation;
    if (++job->barrier_count == job->thread_count) {
        job->barrier_count = 0;
        job->barrier_stop = __atomic_load_n(&job->cancel, __ATOMIC_ACQUIRE) != 0;
        if (!job->barrier_stop) serial_step(job);
        /* release: a thread that sees the new generation polling also sees the step's writes */
        __atomic_store_n(&job->barrier_generation, gen + 1, __ATOMIC_RELEASE);
        pthread_cond_broadcast(&job->barrier_cv);
    } else {
        pthread_mutex_unlock(&job->mu);
        double until = kdrt__now() + BARRIER_POLL_SECONDS;
        for (int i = 1; job->barrier_poll; i++) {
            if (__atomic_load_n(&job->barrier_generation, __ATOMIC_ACQUIRE) != gen) break;
            cpu_relax();
            if (i % BARRIER_POLLS_PER_CLOCK == 0) {
                if (kdrt__now() > until) break;
                sched_yield();
            }
        }
        pthread_mutex_lock(&job->mu);
        while (gen == job->barrier_generation) pthread_cond_wait(&job->barrier_cv, &job->mu);
    }
    bool stop = job->barrier_stop;
    pthread_mutex_unlock(&job->mu);
    return stop;
}

static void deliver_report(kdrt_job *job)
{
    job->report_pending = false;
    job->last_image = job->report.rgb;
    job->last_spacing = job->report.spacing;
    job->have_image = true;
    if (!job->callback) return;
    in_callback = job;
    int r = job->callback(job->user, &job->report);
    in_callback = NULL;
    if (r != 0) __atomic_store_n(&job->cancel, 1, __ATOMIC_RELEASE);
}

/* Busy times (kdrt_job_level.busy_max / busy_mean) are the worker's CPU time in the phase, not
 * wall time: on a loaded machine the wall time of a phase is mostly how often the thread was
 * preempted, which says nothing about how evenly the cost buffer split the work. Two reads per
 * phase and thread (about 0.4 us each), so the cost does not matter. */
static double thread_cpu(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void run_frame(kdrt_job *job, worker *w)
{
    for (;;) {
        /* job->phase and the plan were written in the last serial step, before the barrier
         * released us, and do not change until every thread is at the next barrier. */
        const kdrt__phase *p = &job->phases[job->phase];
        bool last = job->phase + 1 == job->phase_count;
        if (w->index == 0 && job->report_pending) deliver_report(job);
        kdrt__prog_frame *f = &job->frame;
        double t0 = thread_cpu();
        for (;;) {
            uint32_t k = __atomic_fetch_add(&job->next_piece, 1, __ATOMIC_RELAXED);
            if (k >= f->piece_n) break;
            float *scratch = f->scratch + 6 * (size_t)f->w * k;
            if (!kdrt__prog_items(&job->ctx, f, p, f->piece_start[k], f->piece_start[k + 1], &job->cancel, scratch,
                                  &w->counters))
                break;
        }
        w->busy += thread_cpu() - t0;
        if (barrier(job)) return;
        if (last) break;
    }
    /* The final report; then the frame has run to its end. */
    if (w->index == 0) {
        if (job->report_pending) deliver_report(job);
        pthread_mutex_lock(&job->mu);
        job->completed = true;
        pthread_mutex_unlock(&job->mu);
    }
}

static void *worker_main(void *arg)
{
    worker *w = arg;
    kdrt_job *job = w->job;
    uint64_t seen = 0;
    pthread_mutex_lock(&job->mu);
    for (;;) {
        while (!job->shutdown && job->generation == seen) pthread_cond_wait(&job->work_cv, &job->mu);
        if (job->shutdown) break;
        seen = job->generation;
        pthread_mutex_unlock(&job->mu);
        run_frame(job, w);
        pthread_mutex_lock(&job->mu);
        if (--job->active == 0) {
            job->status = job->completed ? KDRT_OK : KDRT_ERR_CANCELLED;
            job->stats.status = job->status;
            pthread_cond_broadcast(&job->done_cv);
        }
    }
    pthread_mutex_unlock(&job->mu);
    return NULL;
}

/* Wait until no worker is in a frame (mu held). */
static void wait_idle(kdrt_job *job)
{
    while (job->active > 0) pthread_cond_wait(&job->done_cv, &job->mu);
}

/* Set up and launch a frame; the job is idle and mu held. On failure the job stays idle with
 * status set to the error. */
/* Whether the prepared lights and emitters still describe the scene. Preparing them scans every
 * triangle for emissive materials (about 1 ms on the showcase scene, half of a camera change's
 * latency), and a camera move changes none of it. They depend on the scene's lights and
 * materials (compared byte for byte with copies taken when they were prepared: a difference in
 * padding only costs a rebuild), on area_light_samples, and for the headlight on the camera
 * (then they are rebuilt; without emitters that is cheap). The geometry of a tree's scene is
 * fixed. */
static bool ctx_current(const kdrt_job *job)
{
    const kdrt_scene *sc = job->tree->scene;
    if (!job->ctx_ready || job->ctx_headlight) return false;
    if (job->ctx.opt.area_light_samples != job->opt.render.area_light_samples) return false;
    if (sc->light_count != job->ctx_light_count || sc->material_count != job->ctx_material_count) return false;
    if (sc->light_count && memcmp(sc->lights, job->ctx_lights, sc->light_count * sizeof *sc->lights)) return false;
    if (memcmp(&sc->default_material, &job->ctx_default_material, sizeof sc->default_material)) return false;
    return !sc->material_count ||
           !memcmp(sc->materials, job->ctx_materials, sc->material_count * sizeof *sc->materials);
}

static kdrt_status prepare_ctx(kdrt_job *job)
{
    if (ctx_current(job)) {
        job->ctx.camera = job->camera;
        job->ctx.opt = job->opt.render;
        return KDRT_OK;
    }
    if (job->ctx_ready) kdrt__render_ctx_free(&job->ctx);
    job->ctx_ready = false;
    memset(&job->ctx, 0, sizeof job->ctx);
    job->ctx.scene = job->tree->scene;
    job->ctx.accel = kdrt__tree_accel(job->tree);
    job->ctx.camera = job->camera;
    job->ctx.opt = job->opt.render;
    kdrt_status s = kdrt__render_ctx_init(&job->ctx);
    if (s != KDRT_OK) return s;
    job->ctx_ready = true;
    const kdrt_scene *sc = job->tree->scene;
    free(job->ctx_lights);
    free(job->ctx_materials);
    job->ctx_lights = kdrt__malloc_array(sc->light_count ? sc->light_count : 1, sizeof *sc->lights);
    job->ctx_materials = kdrt__malloc_array(sc->material_count ? sc->material_count : 1, sizeof *sc->materials);
    job->ctx_light_count = sc->light_count;
    job->ctx_material_count = sc->material_count;
    /* without the copies the next frame simply prepares everything again */
    job->ctx_headlight = !job->ctx_lights || !job->ctx_materials ||
                         (sc->light_count == 0 && job->ctx.light_count == 1);
    if (job->ctx_lights && sc->light_count) memcpy(job->ctx_lights, sc->lights, sc->light_count * sizeof *sc->lights);
    job->ctx_default_material = sc->default_material;
    if (job->ctx_materials && sc->material_count)
        memcpy(job->ctx_materials, sc->materials, sc->material_count * sizeof *sc->materials);
    return KDRT_OK;
}

static kdrt_status launch(kdrt_job *job)
{
    kdrt_status s = prepare_ctx(job);
    bool adaptive = job->opt.render.aa_mode == KDRT_AA_ADAPTIVE;
    if (s == KDRT_OK) {
        job->frame.interpolation = job->opt.interpolation;
        s = kdrt__prog_frame_reset(&job->frame, job->camera.width, job->camera.height, pieces(job),
                                   adaptive);
    }
    job->last_image = NULL;
    job->have_image = false;
    job->interp_phases = job->callback != NULL;
    uint32_t frame = job->stats.frame + 1;
    memset(&job->stats, 0, sizeof job->stats);
    job->stats.frame = frame;
    job->stats.threads = job->thread_count;
    if (s != KDRT_OK) {
        job->status = s;
        job->stats.status = s;
        return s;
    }
    job->stats.status = KDRT_ERR_INVALID_STATE;
    job->phase_count = kdrt__prog_phases(job->opt.grid_spacing, adaptive, job->interp_phases, job->phases);
    job->phase = 0;
    job->level = 0;
    job->report_pending = false;
    job->completed = false;
    job->barrier_count = 0;
    for (int i = 0; i < job->thread_count; i++) {
        memset(&job->workers[i].counters, 0, sizeof job->workers[i].counters);
        job->workers[i].busy = 0.0;
    }
    kdrt__prog_plan(&job->frame, &job->phases[0], pieces(job), (uint32_t)job->thread_count);
    __atomic_store_n(&job->next_piece, 0, __ATOMIC_RELAXED);
    __atomic_store_n(&job->cancel, 0, __ATOMIC_RELAXED);
    job->t_start = kdrt__now();
    job->active = job->thread_count;
    job->generation++;
    pthread_cond_broadcast(&job->work_cv);
    return KDRT_OK;
}

static void stop_threads(kdrt_job *job)
{
    pthread_mutex_lock(&job->mu);
    __atomic_store_n(&job->cancel, 1, __ATOMIC_RELEASE);
    wait_idle(job);
    job->shutdown = true;
    pthread_cond_broadcast(&job->work_cv);
    pthread_mutex_unlock(&job->mu);
    for (int i = 0; i < job->threads_started; i++) pthread_join(job->workers[i].thread, NULL);
}

static void job_free(kdrt_job *job)
{
    if (job->ctx_ready) kdrt__render_ctx_free(&job->ctx);
    free(job->ctx_lights);
    free(job->ctx_materials);
    kdrt__prog_frame_free(&job->frame);
    pthread_cond_destroy(&job->barrier_cv);
    pthread_cond_destroy(&job->done_cv);
    pthread_cond_destroy(&job->work_cv);
    pthread_mutex_destroy(&job->mu);
    kdrt_tree_release(job->tree);
    kdrt__aligned_free(job->workers);
    free(job);
}

kdrt_status kdrt_job_start(kdrt_tree *tree, const kdrt_camera *camera, const kdrt_job_options *options,
                           kdrt_job_fn callback, void *user, kdrt_job **out)
{
    CHECK_ARG(out, "kdrt_job_start: out is NULL");
    *out = NULL;
    CHECK_ARG(tree && camera, "kdrt_job_start: %s is NULL", !tree ? "tree" : "camera");
    kdrt_job_options defaults;
    if (!options) {
        kdrt_job_options_init(&defaults);
        options = &defaults;
    }
    kdrt_status s = check_options("kdrt_job_start", options);
    if (s != KDRT_OK) return s;

    kdrt_job *job = calloc(1, sizeof *job);
    if (!job) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "kdrt_job_start: out of memory");
    job->thread_count = kdrt__resolve_threads(options->render.threads);
    job->barrier_poll = job->thread_count <= kdrt__resolve_threads(0);
    job->workers = kdrt__aligned_alloc((size_t)job->thread_count * sizeof *job->workers);
    if (!job->workers) {
        free(job);
        return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "kdrt_job_start: out of memory");
    }
    memset(job->workers, 0, (size_t)job->thread_count * sizeof *job->workers);
    pthread_mutex_init(&job->mu, NULL);
    pthread_cond_init(&job->work_cv, NULL);
    pthread_cond_init(&job->done_cv, NULL);
    pthread_cond_init(&job->barrier_cv, NULL);
    kdrt_tree_retain(tree);
    job->tree = tree;
    job->callback = callback;
    job->user = user;
    job->opt = *options;
    job->camera = *camera;
    job->status = KDRT_OK;

    for (int i = 0; i < job->thread_count; i++) {
        job->workers[i].job = job;
        job->workers[i].index = i;
        if (pthread_create(&job->workers[i].thread, NULL, worker_main, &job->workers[i]) != 0) {
            stop_threads(job);
            job_free(job);
            return kdrt__fail(KDRT_ERR_INTERNAL, "kdrt_job_start: cannot create worker thread %d", i);
        }
        job->threads_started++;
    }
    pthread_mutex_lock(&job->mu);
    s = launch(job);
    pthread_mutex_unlock(&job->mu);
    if (s != KDRT_OK) {
        stop_threads(job);
        job_free(job);
        return s;
    }
    *out = job;
    kdrt__clear_error();
    return KDRT_OK;
}

kdrt_status kdrt_job_restart(kdrt_job *job, const kdrt_camera *camera, const kdrt_job_options *options)
{
    CHECK_ARG(job, "kdrt_job_restart: job is NULL");
    if (in_callback == job)
        return kdrt__fail(KDRT_ERR_INVALID_STATE, "kdrt_job_restart: called from the job's callback");
    if (options) {
        kdrt_status s = check_options("kdrt_job_restart", options);
        if (s != KDRT_OK) return s;
    }
    pthread_mutex_lock(&job->mu);
    __atomic_store_n(&job->cancel, 1, __ATOMIC_RELEASE);
    wait_idle(job);
    if (camera) job->camera = *camera;
    if (options) {
        int32_t threads = job->opt.render.threads;
        job->opt = *options;
        job->opt.render.threads = threads;
    }
    kdrt_status s = launch(job);
    pthread_mutex_unlock(&job->mu);
    if (s == KDRT_OK) kdrt__clear_error();
    return s;
}

void kdrt_job_cancel(kdrt_job *job)
{
    if (job) __atomic_store_n(&job->cancel, 1, __ATOMIC_RELEASE);
}

kdrt_status kdrt_job_wait(kdrt_job *job)
{
    CHECK_ARG(job, "kdrt_job_wait: job is NULL");
    if (in_callback == job)
        return kdrt__fail(KDRT_ERR_INVALID_STATE, "kdrt_job_wait: called from the job's callback");
    pthread_mutex_lock(&job->mu);
    wait_idle(job);
    kdrt_status s = job->status;
    pthread_mutex_unlock(&job->mu);
    if (s == KDRT_ERR_CANCELLED) return kdrt__fail(s, "kdrt_job_wait: the frame was cancelled");
    if (s != KDRT_OK) return kdrt__fail(s, "kdrt_job_wait: the frame could not start");
    kdrt__clear_error();
    return KDRT_OK;
}

/* Idle (no worker in a frame) or inside the job's callback: the buffers are not being written
 * in a way that races with a reader. The idle test locks, so it also orders the reads after the
 * workers' writes. */
static bool readable(const kdrt_job *job)
{
    if (in_callback == job) return true;
    kdrt_job *j = (kdrt_job *)job;
    pthread_mutex_lock(&j->mu);
    bool idle = j->active == 0;
    pthread_mutex_unlock(&j->mu);
    return idle;
}

kdrt_status kdrt_job_copy_image(const kdrt_job *job, float *rgb_out, uint32_t *width, uint32_t *height)
{
    CHECK_ARG(job, "kdrt_job_copy_image: job is NULL");
    CHECK_ARG(rgb_out || width || height, "kdrt_job_copy_image: rgb_out, width and height are all NULL");
    if (!readable(job))
        return kdrt__fail(KDRT_ERR_INVALID_STATE, "kdrt_job_copy_image: the job is running");
    if (in_callback != job && !job->have_image)
        return kdrt__fail(KDRT_ERR_INVALID_STATE, "kdrt_job_copy_image: no image reported yet");
    const size_t bytes = (size_t)job->frame.w * job->frame.h * 3 * sizeof(float);
    if (!rgb_out) {
        /* the size query only */
    } else if (in_callback == job) {
        memcpy(rgb_out, job->report.rgb, bytes);
    } else if (job->last_image) {
        memcpy(rgb_out, job->last_image, bytes);
    } else {
        /* A frame without a callback skipped the INTERP phases (see launch): the level's image
         * is made now, from the canvas, which the idle job no longer writes. */
        kdrt_status s = kdrt__prog_interp_image(&job->frame, job->last_spacing, rgb_out);
        if (s != KDRT_OK) return s;
    }
    if (width) *width = job->frame.w;
    if (height) *height = job->frame.h;
    kdrt__clear_error();
    return KDRT_OK;
}

kdrt_status kdrt_job_get_stats(const kdrt_job *job, kdrt_job_stats *stats)
{
    CHECK_ARG(job && stats, "kdrt_job_get_stats: %s is NULL", !job ? "job" : "stats");
    if (!readable(job))
        return kdrt__fail(KDRT_ERR_INVALID_STATE, "kdrt_job_get_stats: the job is running");
    *stats = job->stats;
    kdrt__clear_error();
    return KDRT_OK;
}

void kdrt_job_destroy(kdrt_job *job)
{
    if (!job || in_callback == job) return;
    stop_threads(job);
    job_free(job);
}

const uint8_t *kdrt__job_traced(const kdrt_job *job, uint32_t *w, uint32_t *h)
{
    if (!readable(job)) return NULL;
    if (w) *w = job->frame.w;
    if (h) *h = job->frame.h;
    return job->frame.traced;
}

const float *kdrt__job_cost(const kdrt_job *job)
{
    return readable(job) ? job->frame.cost : NULL;
}

kdrt_status kdrt__job_level_image(const kdrt_job *job, uint32_t spacing, float *out)
{
    if (!readable(job)) return kdrt__fail(KDRT_ERR_INVALID_STATE, "kdrt__job_level_image: the job is running");
    return kdrt__prog_interp_image(&job->frame, spacing, out);
}
