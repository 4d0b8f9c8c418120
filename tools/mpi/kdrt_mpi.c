/* kdrt_mpi.c - master/worker distribution of frames and tiles over MPI (see kdrt_mpi.h).
 *
 * Protocol (all point-to-point with rank 0, MPI_BYTE):
 *   worker -> 0, TAG_RESULT: a result_header {item, status, seconds, rays} and the item's payload
 *       (tile pixels, or an error message). item == NO_ITEM is a bare request. Every such message
 *       asks for one more item, so a worker that starts with `prefetch` bare requests always
 *       holds up to `prefetch` items and never waits a round trip between two of them.
 *   0 -> worker, TAG_ASSIGN: one uint32, the next item or NO_ITEM (stop).
 * Rank 0 answers every message exactly once, so a worker that has sent prefetch + k messages
 * after rendering k items is finished once it has read prefetch + k answers, and rank 0 knows
 * a worker is finished when it has received prefetch + (items it assigned to it) messages.
 *
 * Waiting: Open MPI's blocking calls poll the network at 100% CPU. On an oversubscribed node (and
 * on rank 0, whose renderer thread shares the cores with the serving thread) that steals time
 * from rendering, so every wait here is MPI_Iprobe/MPI_Test plus a sleep that backs off from
 * 20 us to 1 ms while idle (see backoff(); measured in docs/mpi-benchmark.md). */
#include "kdrt_mpi.h"

#include <errno.h>
#include <math.h>
#include <omp.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

enum { TAG_RESULT = 11, TAG_ASSIGN = 12 };
#define NO_ITEM 0xffffffffu
#define POLL_MIN_NS 20000L
#define POLL_MAX_NS 1000000L

typedef struct result_header {
    uint32_t item;
    int32_t status;
    double seconds;
    double waited;            /* seconds the worker sat idle waiting for this item */
    uint64_t rays;
} result_header;

static char g_error[4096];

const char *kdrt_mpi_last_error(void)
{
    return g_error;
}

static void set_error(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(g_error, sizeof g_error, fmt, ap);
    va_end(ap);
}

uint64_t kdrt_mpi_hash(uint64_t h, const void *data, size_t size)
{
    const unsigned char *p = data;
    for (size_t i = 0; i < size; i++) {
        h ^= p[i];
        h *= 0x100000001b3ull;
    }
    return h;
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* CPU seconds (user + system) of this process so far, all threads. */
static double cpu_seconds(void)
{
    struct rusage ru;
    if (getrusage(RUSAGE_SELF, &ru) != 0) return 0;
    return (double)ru.ru_utime.tv_sec + 1e-6 * (double)ru.ru_utime.tv_usec + (double)ru.ru_stime.tv_sec +
           1e-6 * (double)ru.ru_stime.tv_usec;
}

/* Sleep between polls, backing off from 20 us to 1 ms while nothing arrives: each MPI_Iprobe
 * runs Open MPI's progress engine, and polling every 50 us cost rank 0's serving thread 70% of a
 * core (measured), stolen from the renderer thread beside it. *idle_ns is reset by the caller
 * when a message arrives. A message waits at most 1 ms, hidden by prefetching for tiles. */
static void backoff(long *idle_ns)
{
    struct timespec ts = {0, *idle_ns};
    nanosleep(&ts, NULL);
    *idle_ns = *idle_ns * 2 > POLL_MAX_NS ? POLL_MAX_NS : *idle_ns * 2;
}


/* Wait for a request without spinning (see the file comment). */
static int sleepy_wait(MPI_Request *req)
{
    int flag = 0;
    long idle_ns = POLL_MIN_NS;
    for (;;) {
        int rc = MPI_Test(req, &flag, MPI_STATUS_IGNORE);
        if (rc != MPI_SUCCESS || flag) return rc;
        backoff(&idle_ns);
    }
}

static int sleepy_barrier(MPI_Comm comm)
{
    MPI_Request req;
    int rc = MPI_Ibarrier(comm, &req);
    return rc == MPI_SUCCESS ? sleepy_wait(&req) : rc;
}

/* Sum of every rank's CPU seconds since `since` (its own start value), on rank 0. */
static void sum_cpu(MPI_Comm comm, double since, kdrt_mpi_stats *stats)
{
    double mine = cpu_seconds() - since, total = 0;
    MPI_Request req;
    if (MPI_Ireduce(&mine, &total, 1, MPI_DOUBLE, MPI_SUM, 0, comm, &req) == MPI_SUCCESS) sleepy_wait(&req);
    stats->cpu_seconds = total;
}

static const char *mpi_message(int rc)
{
    static char buf[MPI_MAX_ERROR_STRING];
    int len = 0;
    if (MPI_Error_string(rc, buf, &len) != MPI_SUCCESS) snprintf(buf, sizeof buf, "MPI error %d", rc);
    return buf;
}

/* ------------------------------------------------------------------------------------------ */
/* Input check                                                                                 */
/* ------------------------------------------------------------------------------------------ */

typedef struct rank_identity {
    uint64_t scene_hash;
    uint64_t settings_hash;
    int32_t pid;
    int32_t status;           /* kdrt_status of the hash computation */
    char host[48];
} rank_identity;

int kdrt_mpi_check_inputs(MPI_Comm comm, const kdrt_tree *tree, uint64_t settings_hash)
{
    int rank, size;
    MPI_Comm_rank(comm, &rank);
    MPI_Comm_size(comm, &size);
    rank_identity me;
    memset(&me, 0, sizeof me);
    me.status = kdrt_tree_scene_hash(tree, &me.scene_hash);
    me.settings_hash = settings_hash;
    me.pid = (int32_t)getpid();
    gethostname(me.host, sizeof me.host - 1);
    rank_identity *all = calloc((size_t)size, sizeof *all);
    if (!all) {
        set_error("out of memory");
        return -1;
    }
    int rc = MPI_Allgather(&me, (int)sizeof me, MPI_BYTE, all, (int)sizeof me, MPI_BYTE, comm);
    if (rc != MPI_SUCCESS) {
        set_error("MPI_Allgather of the scene hashes failed: %s", mpi_message(rc));
        free(all);
        return -1;
    }
    int bad = 0;
    size_t len = 0;
    g_error[0] = '\0';
    for (int r = 0; r < size; r++) {
        const char *what = all[r].status != KDRT_OK ? "could not hash its scene"
                         : all[r].scene_hash != all[0].scene_hash ? "has a different scene (.kdtree)"
                         : all[r].settings_hash != all[0].settings_hash ? "has different settings"
                         : NULL;
        if (!what) continue;
        if (!bad)
            len += (size_t)snprintf(g_error + len, sizeof g_error - len,
                                    "inputs differ across ranks: rank 0 (%s) scene hash %016llx, "
                                    "settings %016llx;", all[0].host,
                                    (unsigned long long)all[0].scene_hash,
                                    (unsigned long long)all[0].settings_hash);
        bad++;
        if (len < sizeof g_error)
            len += (size_t)snprintf(g_error + len, sizeof g_error - len,
                                    " rank %d (%s) %s: scene hash %016llx, settings %016llx;", r,
                                    all[r].host, what, (unsigned long long)all[r].scene_hash,
                                    (unsigned long long)all[r].settings_hash);
    }
    if (bad && len < sizeof g_error)
        snprintf(g_error + len, sizeof g_error - len,
                 " every rank must map the same .kdtree file with the same options");
    free(all);
    return bad ? -1 : 0;
}

/* ------------------------------------------------------------------------------------------ */
/* Work queue                                                                                  */
/* ------------------------------------------------------------------------------------------ */

typedef struct sched {
    /* Any rank: render item into buf (capacity max_result); set *bytes. Nonzero status: buf
     * holds a NUL-terminated message. */
    int (*run)(void *user, uint32_t item, void *buf, size_t *bytes, double *seconds, uint64_t *rays);
    /* Rank 0, serialised: an item handed to rank, and its result. */
    void (*assigned)(void *user, uint32_t item, int rank);
    void (*done)(void *user, uint32_t item, int rank, int status, const void *buf, size_t bytes,
                 double seconds, uint64_t rays);
    void *user;
    size_t max_result;
    const uint32_t *order;    /* rank 0: items in hand-out order */
    uint32_t order_n;
    uint32_t prefetch;
    bool handle_signals;

    /* Rank 0 state, guarded by lock. */
    pthread_mutex_t lock;
    uint32_t next, completed;
    kdrt_mpi_stats *stats;
} sched;

static volatile sig_atomic_t g_signal;

static void on_signal(int sig)
{
    g_signal = sig;
}

/* Rank 0: the next item for rank (NO_ITEM when the queue is empty). Caller holds the lock. */
static uint32_t take_item(sched *s, int rank)
{
    if (s->next >= s->order_n) return NO_ITEM;
    uint32_t item = s->order[s->next++];
    if (s->assigned) s->assigned(s->user, item, rank);
    return item;
}

static void *local_worker(void *arg)
{
    sched *s = arg;
    void *buf = malloc(s->max_result ? s->max_result : 1);
    for (;;) {
        pthread_mutex_lock(&s->lock);
        uint32_t item = buf ? take_item(s, 0) : NO_ITEM;
        pthread_mutex_unlock(&s->lock);
        if (item == NO_ITEM) break;
        size_t bytes = 0;
        double sec = 0;
        uint64_t rays = 0;
        int st = s->run(s->user, item, buf, &bytes, &sec, &rays);
        pthread_mutex_lock(&s->lock);
        s->done(s->user, item, 0, st, buf, bytes, sec, rays);
        s->completed++;
        s->stats->render_seconds += sec;
        s->stats->rays += rays;
        s->stats->per_rank_items[0]++;
        pthread_mutex_unlock(&s->lock);
    }
    free(buf);
    return NULL;
}

/* Returns 0 when every item was handed out and answered, -3 when a signal interrupted rank 0,
 * -1 on an MPI or memory error (g_error). */
static int schedule_master(MPI_Comm comm, sched *s)
{
    int size;
    MPI_Comm_size(comm, &size);
    uint64_t *received = calloc((size_t)size, sizeof *received);
    uint64_t *assigned = calloc((size_t)size, sizeof *assigned);
    unsigned char *msg = malloc(sizeof(result_header) + s->max_result);
    if (!received || !assigned || !msg) {
        free(received), free(assigned), free(msg);
        set_error("out of memory");
        return -1;
    }
    struct sigaction sa, old_term, old_int, old_hup;
    if (s->handle_signals) {
        memset(&sa, 0, sizeof sa);
        sa.sa_handler = on_signal;
        sigemptyset(&sa.sa_mask);
        sigaction(SIGTERM, &sa, &old_term);
        sigaction(SIGINT, &sa, &old_int);
        sigaction(SIGHUP, &sa, &old_hup);
    }
    pthread_t thread;
    bool have_thread = pthread_create(&thread, NULL, local_worker, s) == 0;
    if (!have_thread) fprintf(stderr, "kdrender-mpi: rank 0 renders nothing (no thread)\n");
    int result = 0;
    long idle_ns = POLL_MIN_NS;
    for (;;) {
        if (g_signal) {
            result = -3;
            break;
        }
        pthread_mutex_lock(&s->lock);
        bool all_done = s->completed == s->order_n && s->next >= s->order_n;
        pthread_mutex_unlock(&s->lock);
        if (all_done) {
            int w = 1;
            while (w < size && received[w] == s->prefetch + assigned[w]) w++;
            if (w == size) break;
        }
        int flag = 0;
        MPI_Status st;
        int rc = MPI_Iprobe(MPI_ANY_SOURCE, TAG_RESULT, comm, &flag, &st);
        if (rc != MPI_SUCCESS) {
            set_error("MPI_Iprobe failed: %s", mpi_message(rc));
            result = -1;
            break;
        }
        if (!flag) {
            backoff(&idle_ns);
            continue;
        }
        idle_ns = POLL_MIN_NS;
        double t_serve = now();
        int count = 0, src = st.MPI_SOURCE;
        MPI_Get_count(&st, MPI_BYTE, &count);
        rc = MPI_Recv(msg, count, MPI_BYTE, src, TAG_RESULT, comm, MPI_STATUS_IGNORE);
        if (rc != MPI_SUCCESS || (size_t)count < sizeof(result_header)) {
            set_error("receiving from rank %d failed: %s", src,
                      rc != MPI_SUCCESS ? mpi_message(rc) : "short message");
            result = -1;
            break;
        }
        result_header h;
        memcpy(&h, msg, sizeof h);
        received[src]++;
        pthread_mutex_lock(&s->lock);
        s->stats->messages++;
        s->stats->bytes += (uint64_t)count;
        if (h.item != NO_ITEM) {
            s->done(s->user, h.item, src, h.status, msg + sizeof h, (size_t)count - sizeof h,
                    h.seconds, h.rays);
            s->completed++;
            s->stats->result_bytes += (uint64_t)count - sizeof h;
            s->stats->render_seconds += h.seconds;
            s->stats->wait_seconds += h.waited;
            s->stats->rays += h.rays;
            if (src < 256) s->stats->per_rank_items[src]++;
        }
        uint32_t next = take_item(s, src);
        if (next != NO_ITEM) assigned[src]++;
        s->stats->messages++;
        s->stats->bytes += sizeof next;
        pthread_mutex_unlock(&s->lock);
        rc = MPI_Send(&next, (int)sizeof next, MPI_BYTE, src, TAG_ASSIGN, comm);
        if (rc != MPI_SUCCESS) {
            set_error("sending to rank %d failed: %s", src, mpi_message(rc));
            result = -1;
            break;
        }
        s->stats->serve_seconds += now() - t_serve;
    }
    /* After a signal the local renderer may be in the middle of an item: leave it, the caller
     * reports and exits. */
    if (have_thread && result != -3) pthread_join(thread, NULL);
    if (s->handle_signals && result != -3) {
        sigaction(SIGTERM, &old_term, NULL);
        sigaction(SIGINT, &old_int, NULL);
        sigaction(SIGHUP, &old_hup, NULL);
    }
    free(received), free(assigned), free(msg);
    return result;
}

static int schedule_worker(MPI_Comm comm, sched *s)
{
    size_t cap = sizeof(result_header) + s->max_result;
    unsigned char *msg = malloc(cap);
    uint32_t *queue = malloc(s->prefetch * sizeof *queue);
    if (!msg || !queue) {
        free(msg), free(queue);
        set_error("out of memory");
        return -1;
    }
    result_header h = {NO_ITEM, 0, 0, 0, 0};
    memcpy(msg, &h, sizeof h);
    int rc = MPI_SUCCESS;
    for (uint32_t k = 0; k < s->prefetch && rc == MPI_SUCCESS; k++)
        rc = MPI_Send(msg, (int)sizeof h, MPI_BYTE, 0, TAG_RESULT, comm);
    uint32_t outstanding = s->prefetch, head = 0, queued = 0;
    while (rc == MPI_SUCCESS) {
        double t_wait = now();
        bool starved = queued == 0;
        /* Collect answers: wait when there is nothing to do, else just drain what has come. */
        long idle_ns = POLL_MIN_NS;
        while (outstanding > 0) {
            int flag = 0;
            rc = MPI_Iprobe(0, TAG_ASSIGN, comm, &flag, MPI_STATUS_IGNORE);
            if (rc != MPI_SUCCESS) break;
            if (!flag) {
                if (queued > 0) break;
                backoff(&idle_ns);
                continue;
            }
            uint32_t item;
            rc = MPI_Recv(&item, (int)sizeof item, MPI_BYTE, 0, TAG_ASSIGN, comm, MPI_STATUS_IGNORE);
            if (rc != MPI_SUCCESS) break;
            outstanding--;
            if (item != NO_ITEM) queue[(head + queued++) % s->prefetch] = item;
        }
        if (rc != MPI_SUCCESS || queued == 0) break;
        uint32_t item = queue[head];
        head = (head + 1) % s->prefetch;
        queued--;
        size_t bytes = 0;
        h.item = item;
        h.waited = starved ? now() - t_wait : 0;
        h.status = s->run(s->user, item, msg + sizeof h, &bytes, &h.seconds, &h.rays);
        memcpy(msg, &h, sizeof h);
        rc = MPI_Send(msg, (int)(sizeof h + bytes), MPI_BYTE, 0, TAG_RESULT, comm);
        outstanding++;
    }
    if (rc != MPI_SUCCESS) set_error("rank talking to rank 0 failed: %s", mpi_message(rc));
    free(msg), free(queue);
    return rc == MPI_SUCCESS ? 0 : -1;
}

static int schedule(MPI_Comm comm, sched *s)
{
    int rank;
    MPI_Comm_rank(comm, &rank);
    if (s->prefetch == 0) s->prefetch = 1;
    if (rank == 0) return schedule_master(comm, s);
    return schedule_worker(comm, s);
}

/* ------------------------------------------------------------------------------------------ */
/* Frame sequences                                                                             */
/* ------------------------------------------------------------------------------------------ */

void kdrt_mpi_frame_path(const char *output, uint32_t number, char *buf, size_t size)
{
    const char *dot = strrchr(output, '.');
    const char *slash = strrchr(output, '/');
    if (!dot || (slash && dot < slash)) dot = output + strlen(output);
    snprintf(buf, size, "%.*s_%04u%s", (int)(dot - output), output, number, dot);
}

enum { FRAME_PENDING = 0, FRAME_ASSIGNED = 1, FRAME_DONE = 2, FRAME_FAILED = 3, FRAME_SKIPPED = 4 };

typedef struct frames_ctx {
    const kdrt_mpi_frames *job;
    kdrt_camera *camera;
    float *rgb;
    /* rank 0 */
    FILE *journal;
    unsigned char *state;
    int *owner;
    int rank;
    double t0;
} frames_ctx;

static void journal(frames_ctx *c, const char *fmt, ...)
{
    if (!c->journal) return;
    va_list ap;
    va_start(ap, fmt);
    vfprintf(c->journal, fmt, ap);
    va_end(ap);
    /* Flushed line by line: the journal must survive mpirun killing rank 0 (SIGKILL). */
    fflush(c->journal);
}

static int frame_run(void *user, uint32_t item, void *buf, size_t *bytes, double *seconds, uint64_t *rays)
{
    frames_ctx *c = user;
    const kdrt_mpi_frames *j = c->job;
    const kdrt_mpi_view *v = &j->views[item];
    double t0 = now();
    char path[4096];
    kdrt_mpi_frame_path(j->output, j->first_number + item, path, sizeof path);
    kdrt_render_stats st;
    memset(&st, 0, sizeof st);
    kdrt_status s = kdrt_camera_set_view(c->camera, v->eye, v->look_at, v->up);
    if (s == KDRT_OK) s = kdrt_render(j->tree, c->camera, &j->options, c->rgb, &st);
    if (s == KDRT_OK) s = kdrt_image_write(path, c->rgb, j->width, j->height, KDRT_IMAGE_AUTO);
    *seconds = now() - t0;
    *rays = st.primary_rays + st.supersample_rays + st.shadow_rays + st.reflection_rays + st.refraction_rays;
    if (s != KDRT_OK) {
        int n = snprintf(buf, 1024, "%s: %s", path, kdrt_last_error());
        *bytes = (size_t)(n < 1024 ? n : 1023) + 1;
        return (int)s;
    }
    *bytes = 0;
    return 0;
}

static void frame_assigned(void *user, uint32_t item, int rank)
{
    frames_ctx *c = user;
    c->state[item] = FRAME_ASSIGNED;
    c->owner[item] = rank;
    journal(c, "assign %u %d\n", c->job->first_number + item, rank);
}

static void frame_done(void *user, uint32_t item, int rank, int status, const void *buf, size_t bytes,
                       double seconds, uint64_t rays)
{
    frames_ctx *c = user;
    uint32_t number = c->job->first_number + item;
    if (status == 0) {
        c->state[item] = FRAME_DONE;
        journal(c, "done %u %d %.3f\n", number, rank, seconds);
        if (!c->job->quiet) {
            char path[4096];
            kdrt_mpi_frame_path(c->job->output, number, path, sizeof path);
            fprintf(stderr, "kdrender-mpi: rank %d wrote %s (%.3f s)\n", rank, path, seconds);
        }
    } else {
        c->state[item] = FRAME_FAILED;
        const char *m = bytes > 0 ? (const char *)buf : "unknown error";
        journal(c, "fail %u %d %s\n", number, rank, m);
        fprintf(stderr, "kdrender-mpi: frame %u failed on rank %d: %s\n", number, rank, m);
    }
}

/* Read the journal of a previous run and report what it left unfinished. */
static void report_previous_run(const char *path, uint32_t count, uint32_t first)
{
    FILE *f = fopen(path, "r");
    if (!f) return;
    unsigned char *st = calloc(count, 1);
    int *owner = calloc(count, sizeof *owner);
    char line[8192];
    bool in_run = false, ended = false;
    while (st && owner && fgets(line, sizeof line, f)) {
        unsigned n;
        int r;
        if (!strncmp(line, "run ", 4)) {
            memset(st, 0, count);
            in_run = true;
            ended = false;
        } else if (!strncmp(line, "end complete", 12)) {
            ended = true;
        } else if (sscanf(line, "assign %u %d", &n, &r) == 2 && n >= first && n - first < count) {
            st[n - first] = FRAME_ASSIGNED;
            owner[n - first] = r;
        } else if (sscanf(line, "done %u", &n) == 1 && n >= first && n - first < count) {
            st[n - first] = FRAME_DONE;
        } else if (sscanf(line, "fail %u %d", &n, &r) == 2 && n >= first && n - first < count) {
            st[n - first] = FRAME_FAILED;
            owner[n - first] = r;
        }
    }
    fclose(f);
    if (st && owner && in_run && !ended) {
        fprintf(stderr, "kdrender-mpi: the previous run (journal %s) did not finish; frames it left"
                        " unfinished:", path);
        int listed = 0;
        for (uint32_t i = 0; i < count; i++)
            if (st[i] == FRAME_ASSIGNED || st[i] == FRAME_FAILED) {
                fprintf(stderr, " %u (rank %d%s)", first + i, owner[i],
                        st[i] == FRAME_FAILED ? ", failed" : "");
                listed++;
            }
        fprintf(stderr, "%s\n", listed ? "" : " none in flight");
    }
    free(st);
    free(owner);
}

/* List the frames of this run that are not on disk (in flight or never started). */
static uint32_t report_unfinished(frames_ctx *c, const char *why)
{
    const kdrt_mpi_frames *j = c->job;
    uint32_t n_flight = 0, n_pending = 0, n_failed = 0;
    for (uint32_t i = 0; i < j->count; i++) {
        n_flight += c->state[i] == FRAME_ASSIGNED;
        n_pending += c->state[i] == FRAME_PENDING;
        n_failed += c->state[i] == FRAME_FAILED;
    }
    uint32_t total = n_flight + n_pending + n_failed;
    if (!total) return 0;
    fprintf(stderr, "kdrender-mpi: %s; %u frame(s) unfinished", why, total);
    if (n_flight) {
        fprintf(stderr, "\n  in flight (the rank may have died):");
        for (uint32_t i = 0; i < j->count; i++)
            if (c->state[i] == FRAME_ASSIGNED) fprintf(stderr, " %u (rank %d)", j->first_number + i, c->owner[i]);
    }
    if (n_failed) {
        fprintf(stderr, "\n  failed:");
        for (uint32_t i = 0; i < j->count; i++)
            if (c->state[i] == FRAME_FAILED) fprintf(stderr, " %u (rank %d)", j->first_number + i, c->owner[i]);
    }
    if (n_pending) {
        fprintf(stderr, "\n  not started:");
        uint32_t shown = 0;
        for (uint32_t i = 0; i < j->count && shown < 200; i++)
            if (c->state[i] == FRAME_PENDING) fprintf(stderr, " %u", j->first_number + i), shown++;
        if (n_pending > shown) fprintf(stderr, " ... (%u more)", n_pending - shown);
    }
    fprintf(stderr, "\n  rerun the same command to render them (frames on disk are skipped)\n");
    return total;
}

int kdrt_mpi_render_frames(MPI_Comm comm, const kdrt_mpi_frames *j, kdrt_mpi_stats *stats_out)
{
    int rank, size;
    MPI_Comm_rank(comm, &rank);
    MPI_Comm_size(comm, &size);
    MPI_Comm_set_errhandler(comm, MPI_ERRORS_RETURN);
    kdrt_mpi_stats stats;
    memset(&stats, 0, sizeof stats);
    stats.items = j->count;
    stats.ranks = size;
    frames_ctx c;
    memset(&c, 0, sizeof c);
    c.job = j;
    c.rank = rank;
    int err = 0;
    kdrt_mpi_view v0 = j->views[0];
    if (kdrt_camera_create(v0.eye, v0.look_at, v0.up, j->fov, j->width, j->height, &c.camera) != KDRT_OK) {
        set_error("camera: %s", kdrt_last_error());
        err = 1;
    }
    c.rgb = malloc((size_t)j->width * j->height * 3 * sizeof(float));
    if (!c.rgb) set_error("out of memory for a %ux%u frame", j->width, j->height), err = 1;

    /* Ranks and hosts for the journal (so a test or a person can tell which pid was which rank). */
    rank_identity me, *all = rank == 0 ? calloc((size_t)size, sizeof *all) : NULL;
    memset(&me, 0, sizeof me);
    me.pid = (int32_t)getpid();
    gethostname(me.host, sizeof me.host - 1);
    MPI_Gather(&me, (int)sizeof me, MPI_BYTE, all, (int)sizeof me, MPI_BYTE, 0, comm);

    uint32_t *order = NULL, order_n = 0;
    if (rank == 0 && !err) {
        c.state = calloc(j->count, 1);
        c.owner = calloc(j->count, sizeof *c.owner);
        order = malloc(j->count * sizeof *order);
        if (!c.state || !c.owner || !order || !all) set_error("out of memory"), err = 1;
    }
    if (rank == 0 && !err) {
        report_previous_run(j->journal, j->count, j->first_number);
        c.journal = fopen(j->journal, "a");
        if (!c.journal) set_error("cannot open the journal %s: %s", j->journal, strerror(errno)), err = 1;
    }
    if (rank == 0 && !err) {
        journal(&c, "run %lld ranks %d frames %u first %u size %ux%u\n", (long long)time(NULL), size,
                j->count, j->first_number, j->width, j->height);
        for (int r = 0; r < size; r++) journal(&c, "rank %d host %s pid %d\n", r, all[r].host, all[r].pid);
        for (uint32_t i = 0; i < j->count; i++) {
            char path[4096];
            kdrt_mpi_frame_path(j->output, j->first_number + i, path, sizeof path);
            if (!j->force && access(path, F_OK) == 0) {
                c.state[i] = FRAME_SKIPPED;
                journal(&c, "skip %u\n", j->first_number + i);
                stats.items_skipped++;
            } else {
                order[order_n++] = i;
            }
        }
        if (!j->quiet && stats.items_skipped)
            fprintf(stderr, "kdrender-mpi: %u of %u frames already on disk, %u to render on %d rank(s)\n",
                    stats.items_skipped, j->count, order_n, size);
    }
    free(all);
    /* Everyone learns whether any rank failed to set up, so nobody waits for a dead peer. */
    int any_err = 0;
    MPI_Allreduce(&err, &any_err, 1, MPI_INT, MPI_MAX, comm);
    int result = 0;
    if (any_err) {
        if (!err) set_error("another rank failed to set up");
        result = -1;
        goto out;
    }
    sched s;
    memset(&s, 0, sizeof s);
    s.run = frame_run;
    s.assigned = frame_assigned;
    s.done = frame_done;
    s.user = &c;
    s.max_result = 1024;
    s.order = order;
    s.order_n = order_n;
    s.prefetch = j->prefetch;
    s.handle_signals = true;
    s.stats = &stats;
    pthread_mutex_init(&s.lock, NULL);
    double t0 = now(), cpu0 = cpu_seconds();
    int rc = schedule(comm, &s);
    stats.seconds = now() - t0;
    if (rc != -3) sum_cpu(comm, cpu0, &stats);
    if (rank == 0) {
        for (uint32_t i = 0; i < j->count; i++) {
            stats.items_done += c.state[i] == FRAME_DONE;
            stats.items_failed += c.state[i] == FRAME_FAILED;
        }
        if (rc == -3) {
            char why[128];
            snprintf(why, sizeof why, "interrupted by signal %d (mpirun stops the job when a rank dies)",
                     (int)g_signal);
            report_unfinished(&c, why);
            journal(&c, "end aborted signal %d\n", (int)g_signal);
            result = -3;
        } else if (rc != 0) {
            report_unfinished(&c, g_error);
            journal(&c, "end incomplete\n");
            result = -1;
        } else if (report_unfinished(&c, "some frames failed")) {
            journal(&c, "end incomplete\n");
            result = 1;
        } else {
            journal(&c, "end complete\n");
        }
    } else if (rc != 0) {
        result = -1;
    }
    if (result != -3) pthread_mutex_destroy(&s.lock);
    int r0 = result;
    /* Rank 0's verdict is the job's. */
    if (result != -3) {
        sleepy_barrier(comm);
        MPI_Bcast(&r0, 1, MPI_INT, 0, comm);
        result = r0;
    }
out:
    if (c.journal) fclose(c.journal);
    if (stats_out) *stats_out = stats;
    free(order);
    free(c.state);
    free(c.owner);
    free(c.rgb);
    kdrt_camera_release(c.camera);
    return result;
}

/* ------------------------------------------------------------------------------------------ */
/* One large image                                                                             */
/* ------------------------------------------------------------------------------------------ */

typedef struct image_ctx {
    const kdrt_mpi_image *job;
    uint32_t width, height, nx, ny, tile;
    float *image;   /* rank 0 */
    int failed;
    char failure[512];
} image_ctx;

static void tile_rect(const image_ctx *c, uint32_t item, uint32_t *x0, uint32_t *y0, uint32_t *w, uint32_t *h)
{
    *x0 = (item % c->nx) * c->tile;
    *y0 = (item / c->nx) * c->tile;
    *w = c->width - *x0 < c->tile ? c->width - *x0 : c->tile;
    *h = c->height - *y0 < c->tile ? c->height - *y0 : c->tile;
}

static int tile_run(void *user, uint32_t item, void *buf, size_t *bytes, double *seconds, uint64_t *rays)
{
    image_ctx *c = user;
    uint32_t x0, y0, w, h;
    tile_rect(c, item, &x0, &y0, &w, &h);
    kdrt_render_stats st;
    memset(&st, 0, sizeof st);
    double t0 = now();
    kdrt_status s = kdrt_render_tile(c->job->tree, c->job->camera, &c->job->options, x0, y0, w, h, buf, &st);
    *seconds = now() - t0;
    *rays = st.primary_rays + st.supersample_rays + st.shadow_rays + st.reflection_rays + st.refraction_rays;
    if (s != KDRT_OK) {
        int n = snprintf(buf, 512, "tile %u: %s", item, kdrt_last_error());
        *bytes = (size_t)(n < 512 ? n : 511) + 1;
        return (int)s;
    }
    *bytes = (size_t)w * h * 3 * sizeof(float);
    return 0;
}

static void tile_done(void *user, uint32_t item, int rank, int status, const void *buf, size_t bytes,
                      double seconds, uint64_t rays)
{
    image_ctx *c = user;
    uint32_t x0, y0, w, h;
    tile_rect(c, item, &x0, &y0, &w, &h);
    if (status != 0 || bytes != (size_t)w * h * 3 * sizeof(float)) {
        if (!c->failed)
            snprintf(c->failure, sizeof c->failure, "rank %d: %s", rank,
                     status != 0 && bytes ? (const char *)buf : "tile of the wrong size");
        c->failed++;
        return;
    }
    const float *src = buf;
    for (uint32_t y = 0; y < h; y++)
        memcpy(c->image + 3 * ((size_t)(y0 + y) * c->width + x0), src + 3 * (size_t)y * w,
               3 * (size_t)w * sizeof(float));
}

/* Sort key: decreasing cost, then increasing index (a deterministic order). */
static const double *g_cost;
static int by_cost(const void *a, const void *b)
{
    uint32_t i = *(const uint32_t *)a, k = *(const uint32_t *)b;
    if (g_cost[i] != g_cost[k]) return g_cost[i] < g_cost[k] ? 1 : -1;
    return i < k ? -1 : i > k;
}

/* Coarse pre-pass: the camera at 1/f of the resolution, each tile's region of it timed. Every rank
 * times a 1/size share (tile i on rank i % size), then a sum-allreduce gives all the costs; the
 * time is measured with the same render options, so supersampling and deep reflections count.
 * This is the cost buffer of the progressive renderer's first level, per tile. */
static int prepass(MPI_Comm comm, image_ctx *c, double *cost)
{
    int rank, size;
    MPI_Comm_rank(comm, &rank);
    MPI_Comm_size(comm, &size);
    const kdrt_mpi_image *j = c->job;
    uint32_t f = j->prepass, cw = (c->width + f - 1) / f, ch = (c->height + f - 1) / f;
    float eye[3], look[3], up[3], fov;
    kdrt_camera_get_view(j->camera, eye, look, up);
    kdrt_camera_get_lens(j->camera, &fov, NULL, NULL);
    kdrt_camera *coarse = NULL;
    if (kdrt_camera_create(eye, look, up, fov, cw, ch, &coarse) != KDRT_OK) {
        set_error("pre-pass camera: %s", kdrt_last_error());
        return -1;
    }
    uint32_t n = c->nx * c->ny;
    double *mine = calloc(n, sizeof *mine);
    uint32_t ctile = (c->tile + f - 1) / f;
    int threads = j->options.threads > 0 ? j->options.threads : omp_get_max_threads();
    int bad = 0;
    if (mine) {
#pragma omp parallel num_threads(threads)
        {
            kdrt_render_options o = j->options;
            o.threads = 1;
            float *buf = malloc((size_t)ctile * ctile * 3 * sizeof(float));
            if (!buf) bad = 1;
#pragma omp for schedule(dynamic, 1)
            for (uint32_t i = (uint32_t)rank; i < n; i += (uint32_t)size) {
                if (!buf) continue;
                uint32_t tx = i % c->nx, ty = i / c->nx;
                uint32_t x0 = tx * c->tile / f, y0 = ty * c->tile / f;
                uint32_t x1 = ((tx + 1) * c->tile + f - 1) / f, y1 = ((ty + 1) * c->tile + f - 1) / f;
                if (x1 > cw) x1 = cw;
                if (y1 > ch) y1 = ch;
                if (x0 >= x1) x0 = x1 - 1;
                if (y0 >= y1) y0 = y1 - 1;
                if (x1 - x0 > ctile) x1 = x0 + ctile;
                if (y1 - y0 > ctile) y1 = y0 + ctile;
                double t0 = now();
                if (kdrt_render_tile(j->tree, coarse, &o, x0, y0, x1 - x0, y1 - y0, buf, NULL) != KDRT_OK) bad = 1;
                mine[i] = now() - t0;
            }
            free(buf);
        }
    }
    kdrt_camera_release(coarse);
    int rc = mine ? MPI_SUCCESS : MPI_ERR_NO_MEM;
    if (mine) {
        MPI_Request req;
        rc = MPI_Iallreduce(mine, cost, (int)n, MPI_DOUBLE, MPI_SUM, comm, &req);
        if (rc == MPI_SUCCESS) rc = sleepy_wait(&req);
    }
    free(mine);
    if (rc != MPI_SUCCESS || bad) {
        set_error("pre-pass failed: %s", rc != MPI_SUCCESS ? mpi_message(rc) : kdrt_last_error());
        return -1;
    }
    return 0;
}

int kdrt_mpi_render_image(MPI_Comm comm, const kdrt_mpi_image *j, kdrt_mpi_stats *stats_out, float **rgb_out)
{
    int rank, size;
    MPI_Comm_rank(comm, &rank);
    MPI_Comm_size(comm, &size);
    MPI_Comm_set_errhandler(comm, MPI_ERRORS_RETURN);
    kdrt_mpi_stats stats;
    memset(&stats, 0, sizeof stats);
    stats.ranks = size;
    image_ctx c;
    memset(&c, 0, sizeof c);
    c.job = j;
    kdrt_camera_get_lens(j->camera, NULL, &c.width, &c.height);
    c.tile = j->tile ? j->tile : 128;
    c.nx = (c.width + c.tile - 1) / c.tile;
    c.ny = (c.height + c.tile - 1) / c.tile;
    uint32_t n = c.nx * c.ny;
    stats.items = n;
    int err = 0;
    double *cost = calloc(n, sizeof *cost);
    uint32_t *order = malloc(n * sizeof *order);
    if (!cost || !order) err = 1, set_error("out of memory");
    if (rank == 0 && !err) {
        c.image = malloc((size_t)c.width * c.height * 3 * sizeof(float));
        if (!c.image) err = 1, set_error("out of memory for the %ux%u image on rank 0", c.width, c.height);
    }
    int any_err = 0;
    MPI_Allreduce(&err, &any_err, 1, MPI_INT, MPI_MAX, comm);
    int result = 0;
    if (any_err) {
        if (!err) set_error("another rank failed to set up");
        result = -1;
        goto out;
    }
    double t0 = now(), cpu0 = cpu_seconds();
    for (uint32_t i = 0; i < n; i++) order[i] = i;
    if (j->prepass > 0) {
        if (prepass(comm, &c, cost) != 0) {
            result = -1;
            goto out;
        }
        /* Longest processing time first (Graham 1969): the last tiles handed out are the cheap
         * ones, so the ranks finish within about one small tile of each other. */
        g_cost = cost;
        qsort(order, n, sizeof *order, by_cost);
    }
    stats.prepass_seconds = now() - t0;
    sched s;
    memset(&s, 0, sizeof s);
    s.run = tile_run;
    s.done = tile_done;
    s.user = &c;
    s.max_result = (size_t)c.tile * c.tile * 3 * sizeof(float);
    if (s.max_result < 512) s.max_result = 512;
    s.order = order;
    s.order_n = n;
    s.prefetch = j->prefetch;
    s.stats = &stats;
    pthread_mutex_init(&s.lock, NULL);
    int rc = schedule(comm, &s);
    pthread_mutex_destroy(&s.lock);
    stats.seconds = now() - t0;
    if (rc == 0) sum_cpu(comm, cpu0, &stats);
    if (rc != 0) {
        result = -1;
    } else if (rank == 0) {
        stats.items_done = n - (uint32_t)c.failed;
        stats.items_failed = (uint32_t)c.failed;
        if (c.failed) {
            set_error("%d tile(s) failed, first: %s", c.failed, c.failure);
            result = 1;
        } else if (j->output) {
            double tw = now();
            if (kdrt_image_write(j->output, c.image, c.width, c.height, KDRT_IMAGE_AUTO) != KDRT_OK) {
                set_error("%s", kdrt_last_error());
                result = -2;
            }
            stats.write_seconds = now() - tw;
        }
    }
    sleepy_barrier(comm);
    MPI_Bcast(&result, 1, MPI_INT, 0, comm);
out:
    if (rank == 0 && rgb_out && result >= 0) *rgb_out = c.image;
    else free(c.image);
    if (stats_out) *stats_out = stats;
    free(cost);
    free(order);
    return result;
}
