#!/usr/bin/env python3
"""Render a camera path over MPI ranks with mpi4py and the kdrt ctypes bindings.

    mpirun -np 4 python3 mpi_frames.py scene.kdtree --frames 100 -o out/frame.png [--threads 2]

The same scheme as the C tool kdrender-mpi (tools/mpi/), in about a hundred lines:
  * every rank memory-maps the same .kdtree (kdrt.Tree.load) and the scene hashes are compared
    across ranks (allgather); a mismatch stops the job with the ranks that differ;
  * the camera path is kdrender's --frames orbit: fit the scene seen from +z and a little above,
    then frame k is the start camera orbited k times by 360/N degrees to the right, written as
    NAME_0001.EXT, ... (so the frames are bit-identical to kdrender's and kdrender-mpi's);
  * rank 0 hands frames out on request (dynamic load balance); a helper thread on rank 0 serves
    the requests so that rank 0 renders frames too;
  * each frame is written by the rank that rendered it; kdrt.write_image writes a temporary file
    and renames it, so a file on disk is always complete and a rerun skips it (resume).
Rank 0 prints the frames that were handed out but never reported back if the job is stopped
(mpirun stops every rank when one dies), and a rerun renders them.
"""
import argparse
import os
import signal
import sys
import threading
import time

import numpy as np
from mpi4py import MPI

import kdrt

REQUEST, ASSIGN = 1, 2


def frame_path(output, number):
    """kdrender's rule: name.png, 3 -> name_0003.png."""
    stem, ext = os.path.splitext(output)
    return "%s_%04d%s" % (stem, number, ext)


def camera_path(tree, frames, width, height, fov):
    """(eye, look_at, up) of every frame, computed like kdrender (float32 throughout)."""
    info = tree.scene.info
    lo = np.array(info.bounds_min, np.float32)
    hi = np.array(info.bounds_max, np.float32)
    centre = np.float32(0.5) * (lo + hi)
    eye = centre + np.array([0, 0.35, 1], np.float32)
    views = []
    with kdrt.Camera(eye, centre, (0, 1, 0), fov, width, height) as cam:
        cam.fit(tree.scene)
        for f in range(frames):
            if f > 0:
                cam.orbit("right", 360.0 / frames)
            views.append(cam.view)
    return views


def sleepy_recv(comm, source, tag, status=None):
    """recv without Open MPI's busy polling, which would steal a core from the renderers."""
    while not comm.iprobe(source=source, tag=tag, status=status):
        time.sleep(0.0005)
    return comm.recv(source=status.Get_source() if status else source, tag=tag)


def coordinator(comm, todo, lock, state):
    """Rank 0's serving thread: answer every request with the next frame or None (stop)."""
    stopped = 0
    while stopped < comm.Get_size() - 1:
        status = MPI.Status()
        done, seconds = sleepy_recv(comm, MPI.ANY_SOURCE, REQUEST, status)
        src = status.Get_source()
        with lock:
            if done is not None:
                state["flight"].pop(done, None)
                print("rank %d wrote frame %d (%.3f s)" % (src, done, seconds), file=sys.stderr)
            frame = todo.pop(0) if todo else None
            if frame is not None:
                state["flight"][frame] = src
        comm.send(frame, dest=src, tag=ASSIGN)
        stopped += frame is None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("kdtree")
    ap.add_argument("-o", "--output", required=True)
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--fov", type=float, default=45.0)
    ap.add_argument("--threads", type=int, default=0, help="render threads per rank")
    ap.add_argument("--force", action="store_true", help="re-render frames on disk")
    args = ap.parse_args()
    width, height = (int(v) for v in args.size.split("x"))

    comm = MPI.COMM_WORLD
    rank, size = comm.Get_rank(), comm.Get_size()
    tree = kdrt.Tree.load(args.kdtree)              # memory-mapped on every rank
    hashes = comm.allgather((tree.scene_hash, MPI.Get_processor_name()))
    bad = [(r, h) for r, h in enumerate(hashes) if h[0] != hashes[0][0]]
    if bad:
        if rank == 0:
            print("mpi_frames: ranks map different scenes: rank 0 %016x; %s" % (
                hashes[0][0], ", ".join("rank %d (%s) %016x" % (r, h[1], h[0]) for r, h in bad)),
                file=sys.stderr)
        comm.Abort(2)
    views = camera_path(tree, args.frames, width, height, args.fov)
    options = kdrt.RenderOptions(threads=args.threads)
    camera = kdrt.Camera(views[0][0], views[0][1], views[0][2], args.fov, width, height)

    def render(frame):
        t0 = time.monotonic()
        camera.set_view(*views[frame - 1])
        kdrt.write_image(frame_path(args.output, frame), kdrt.render(tree, camera, options))
        return time.monotonic() - t0

    if rank == 0:
        todo = [f for f in range(1, args.frames + 1)
                if args.force or not os.path.exists(frame_path(args.output, f))]
        print("mpi_frames: %d of %d frames to render on %d rank(s)"
              % (len(todo), args.frames, size), file=sys.stderr)
        lock, state = threading.Lock(), {"flight": {}}

        def stopped(sig, _frame):
            with lock:
                print("mpi_frames: stopped by signal %d; unfinished frames: in flight %s, not"
                      " started %s; rerun to complete" % (sig, sorted(state["flight"].items()),
                                                          todo), file=sys.stderr)
            os._exit(4)
        signal.signal(signal.SIGTERM, stopped)
        server = threading.Thread(target=coordinator, args=(comm, todo, lock, state), daemon=True)
        server.start()
        while True:                                 # rank 0 renders from the same queue
            with lock:
                frame = todo.pop(0) if todo else None
                if frame is not None:
                    state["flight"][frame] = 0
            if frame is None:
                break
            seconds = render(frame)
            with lock:
                state["flight"].pop(frame, None)
                print("rank 0 wrote frame %d (%.3f s)" % (frame, seconds), file=sys.stderr)
        while server.is_alive():                    # join() would block SIGTERM handling
            server.join(0.1)
    else:
        done, seconds = None, 0.0
        while True:
            comm.send((done, seconds), dest=0, tag=REQUEST)
            done = sleepy_recv(comm, 0, ASSIGN)
            if done is None:
                break
            seconds = render(done)
    comm.Barrier()
    camera.close()
    tree.close()


if __name__ == "__main__":
    main()
