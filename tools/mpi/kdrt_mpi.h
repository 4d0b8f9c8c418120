/* kdrt_mpi.h - distributed rendering over MPI on top of the public libkdrt API (include/kdrt.h).
 *
 * libkdrt itself stays MPI-free; this small helper library (built only when MPI is found) holds
 * what kdrender-mpi needs, and is usable from other MPI programs:
 *
 *   kdrt_mpi_check_inputs()  every rank hashes its memory-mapped .kdtree (kdrt_tree_scene_hash)
 *                            and its settings; MPI_Allgather compares them and a mismatch is
 *                            reported with the ranks and hosts involved (no scene broadcast: each
 *                            rank maps the file itself).
 *   kdrt_mpi_schedule()      a master/worker work queue: rank 0 hands out items (frames, tiles)
 *                            one request at a time in a given order; every result message is
 *                            also the request for the next item. Rank 0 renders too, on a local
 *                            worker thread, while its main thread serves the queue, so N ranks
 *                            give N renderers. Only the main thread calls MPI
 *                            (MPI_THREAD_FUNNELED).
 *   kdrt_mpi_render_frames() a camera path: each frame rendered and written (atomically, by
 *                            kdrt_image_write's temp-and-rename) by the rank that rendered it;
 *                            frames already on disk are skipped (resume); rank 0 keeps a journal.
 *   kdrt_mpi_render_image()  one large image: tiles ordered by the cost of a coarse pre-pass,
 *                            longest first, gathered on rank 0 (MPI_Send of float tiles) and
 *                            written once.
 *
 * Failure model (Open MPI 4.1 without ULFM): when a process dies, mpirun terminates the whole
 * job. Rank 0 therefore journals every assignment and completion (one line each, flushed), and on
 * SIGTERM/SIGINT lists the frames that were in flight and those never started; a rerun reads the
 * journal, reports the previous run's unfinished frames and renders exactly those that are not on
 * disk. The communicator uses MPI_ERRORS_RETURN so failed calls are reported with their MPI error
 * string instead of an immediate abort where the MPI library can still return. */
#ifndef KDRT_MPI_H
#define KDRT_MPI_H

#include "kdrt.h"

#include <mpi.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* Per-run counters, filled on rank 0 (bytes as seen by rank 0: both directions). */
typedef struct kdrt_mpi_stats {
    uint32_t items;            /* items of the run (frames or tiles) */
    uint32_t items_done;       /* rendered in this run */
    uint32_t items_skipped;    /* frames already on disk */
    uint32_t items_failed;
    uint64_t messages;         /* point-to-point messages exchanged with rank 0 */
    uint64_t bytes;            /* their payload bytes */
    uint64_t result_bytes;     /* of which result payloads (tile pixels) */
    double seconds;            /* wall clock of the distributed phase on rank 0 */
    double prepass_seconds;    /* tiles: the coarse cost pre-pass (wall clock, all ranks) */
    double render_seconds;     /* sum over ranks of time spent inside the render callbacks */
    double wait_seconds;       /* sum over workers of time idle waiting for an item (the first
                                  wait of each worker, from its start, is included) */
    double serve_seconds;      /* rank 0's main thread: receiving, bookkeeping, answering */
    double cpu_seconds;        /* sum over ranks of CPU time (user + system) of the run */
    double write_seconds;      /* image: rank 0 writing the gathered image (after `seconds`) */
    uint64_t rays;             /* all rays of the run */
    int ranks;
    uint32_t per_rank_items[256]; /* items rendered by rank r (r < 256) */
} kdrt_mpi_stats;

/* Rank 0's message for a mismatch or failure; "" when none. */
const char *kdrt_mpi_last_error(void);

/* Compare the scene hash of tree and the caller's settings hash across comm. Returns 0 when all
 * ranks agree, else -1 on every rank, with kdrt_mpi_last_error() naming the ranks, hosts and
 * hashes that differ. Collective. */
int kdrt_mpi_check_inputs(MPI_Comm comm, const kdrt_tree *tree, uint64_t settings_hash);

/* FNV-1a 64 over bytes, to be chained (start with KDRT_MPI_HASH_INIT). */
#define KDRT_MPI_HASH_INIT 0xcbf29ce484222325ull
uint64_t kdrt_mpi_hash(uint64_t h, const void *data, size_t size);

/* A camera view of one frame. */
typedef struct kdrt_mpi_view {
    float eye[3], look_at[3], up[3];
} kdrt_mpi_view;

typedef struct kdrt_mpi_frames {
    const kdrt_tree *tree;
    const kdrt_mpi_view *views;  /* count views, the same on every rank */
    uint32_t count;
    uint32_t first_number;       /* number of views[0] in the file name (kdrender: 1) */
    float fov;
    uint32_t width, height;
    kdrt_render_options options; /* options.threads = OpenMP threads per rank */
    const char *output;          /* "dir/name.png" -> dir/name_0001.png, ... */
    const char *journal;         /* rank 0's journal file */
    bool force;                  /* re-render frames already on disk */
    bool quiet;
    uint32_t prefetch;           /* items a worker holds at once (1: none ahead) */
} kdrt_mpi_frames;

/* The file name of frame `number` (kdrender's rule: name.png, 3 -> name_0003.png). */
void kdrt_mpi_frame_path(const char *output, uint32_t number, char *buf, size_t size);

/* Render a frame sequence over comm. Collective. Returns 0 when every frame is on disk at the
 * end, 1 when some frames failed (listed on stderr by rank 0 and in the journal), -1 on a setup
 * error (kdrt_mpi_last_error()). stats may be NULL. */
int kdrt_mpi_render_frames(MPI_Comm comm, const kdrt_mpi_frames *job, kdrt_mpi_stats *stats);

typedef struct kdrt_mpi_image {
    const kdrt_tree *tree;
    const kdrt_camera *camera;   /* the full-size camera, the same on every rank */
    kdrt_render_options options;
    uint32_t tile;               /* edge of a distributed tile in pixels */
    uint32_t prepass;            /* subsampling factor of the cost pre-pass; 0: no pre-pass,
                                    tiles in row-major order */
    const char *output;          /* written by rank 0 */
    bool quiet;
    uint32_t prefetch;
} kdrt_mpi_image;

/* Render one image over comm; rank 0 gathers and writes it. Collective. Returns 0 on success,
 * 1 when a tile failed, -1 on a setup error, -2 when the image could not be written. If rgb_out
 * is not NULL, rank 0 stores a pointer to the image there (caller frees); else it is freed. */
int kdrt_mpi_render_image(MPI_Comm comm, const kdrt_mpi_image *job, kdrt_mpi_stats *stats,
                          float **rgb_out);

#endif
