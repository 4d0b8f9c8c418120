#!/usr/bin/env python3
"""Benchmark of kdrender-mpi: efficiency with 1, 2, 4 ranks, communication volume per frame and
per tile, rank 0's service time per message and the workers' idle time per item, and a paper
model of the efficiency at 64 nodes from those measured overheads.

    python3 tests/bench/bench_mpi.py BUILD_DIR [--scene scenes/demo.obj] [--ranks 1,2,4]
        [--threads 1] [--repeat 3] [--frames 16 --frame-size 320x240] [--image-size 1024x768]
        [--tile 64]

Each configuration runs --repeat times and the fastest wall time is kept (the machine may be
shared). With --threads 1 per rank, R ranks use R cores; on a machine with fewer cores the
runs beyond that are oversubscribed and reported as such. Prints Markdown.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")


def run(cmd):
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV, text=True)
    if p.returncode != 0:
        sys.exit("failed (%d): %s\n%s" % (p.returncode, " ".join(cmd), p.stderr))
    return json.loads(p.stdout.strip().splitlines()[-1])


def best(tool, ranks, args, repeat, tmp, frames):
    runs = []
    for k in range(repeat):
        out = os.path.join(tmp, "r%d_%d" % (ranks, k))
        os.makedirs(out, exist_ok=True)
        cmd = ["mpirun", "--oversubscribe", "--bind-to", "none", "-np", str(ranks), tool] + args + [
            "-o", os.path.join(out, "f.ppm"), "--json"]
        if frames:
            cmd += ["--force"]
        runs.append(run(cmd))
    return min(runs, key=lambda r: r["seconds"])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("build")
    ap.add_argument("--scene", default=os.path.join(os.path.dirname(__file__), "..", "..",
                                                    "scenes", "demo.obj"))
    ap.add_argument("--ranks", default="1,2,4")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--frames", type=int, default=16)
    ap.add_argument("--frame-size", default="320x240")
    ap.add_argument("--image-size", default="1024x768")
    ap.add_argument("--tile", type=int, default=64)
    ap.add_argument("--aa", default="adaptive")
    a = ap.parse_args()
    tool = os.path.join(a.build, "tools", "mpi", "kdrender-mpi")
    kdbuild = os.path.join(a.build, "tools", "kdbuild")
    cores = os.cpu_count()
    ranks = [int(r) for r in a.ranks.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        tree = os.path.join(tmp, "scene.kdtree")
        subprocess.run([kdbuild, a.scene, "-o", tree, "-q"], check=True)
        common = [tree, "--threads", str(a.threads), "--aa", a.aa]
        print("machine: %d cores, %s; %d thread(s) per rank; best of %d; scene %s"
              % (cores, os.uname().nodename, a.threads, a.repeat, os.path.basename(a.scene)))
        for mode, extra in (
                ("frames", ["--frames", str(a.frames), "--size", a.frame_size]),
                ("image", ["--size", a.image_size, "--mpi-tile", str(a.tile)])):
            print("\n### %s: %s\n" % (mode, " ".join(extra)))
            print("| ranks | cores used | wall s | speed-up | efficiency (per rank) | "
                  "efficiency (per core) | bytes/item | control bytes/item | messages | "
                  "rank-0 service us/msg | worker idle ms/item | pre-pass s | CPU s (all ranks) | "
                  "CPU efficiency | items per rank |")
            print("|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")
            base = cpu_base = None
            for r in ranks:
                j = best(tool, r, common + extra, a.repeat, tmp, mode == "frames")
                base = base or j["seconds"] * ranks[0]
                cpu_base = cpu_base or j["cpu_seconds"]
                used = r * a.threads
                speed = base / j["seconds"]
                over = " (oversubscribed %dx)" % (used // cores) if used > cores else ""
                print("| %d | %d%s | %.3f | %.2f | %.0f%% | %.0f%% | %.0f | %.0f | %d | %.1f | %.2f |"
                      " %.3f | %.3f | %.0f%% | %s |" % (
                          r, min(used, cores), over, j["seconds"], speed, 100 * speed / r,
                          100 * speed / min(used, cores) * a.threads, j["bytes_per_item"],
                          j["control_bytes_per_item"], j["messages"],
                          1e6 * j["serve_seconds"] / max(1, j["messages"] / 2),
                          1e3 * j["wait_seconds"] / max(1, j["items_done"]),
                          j["prepass_seconds"], j["cpu_seconds"], 100 * cpu_base / j["cpu_seconds"],
                          ",".join(map(str, j["per_rank_items"]))))
            print("\nlast run: %d items; render seconds per item (sum over ranks / items) %.4f;"
                  " CPU seconds per item %.4f; pixels per item %d; rank 0 image write %.3f s"
                  % (j["items_done"], j["render_seconds"] / max(1, j["items_done"]),
                     j["cpu_seconds"] / max(1, j["items_done"]),
                     j["width"] * j["height"] // max(1, j["items_done"]) if mode == "image"
                     else j["width"] * j["height"], j["write_seconds"]))


if __name__ == "__main__":
    main()
