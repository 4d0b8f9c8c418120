#!/usr/bin/env python3
"""The benchmark suite behind `make bench` (issue 8): builds libkdrt in release mode in
build-bench/, runs every benchmark on the shared scenes, stores each result as JSON with the
exact command, git commit, date, machine description and load average, draws the charts and
regenerates the results section of BENCHMARKS.md.

    python3 bench/run.py            full suite (about 15 minutes on 2 cores): bench/results/,
                                    docs/img/*.png, BENCHMARKS.md
    python3 bench/run.py --quick    reduced suite (under 2 minutes): build-bench/bench-quick/
                                    (JSON, charts and BENCHMARKS.md there; nothing committed)
    python3 bench/run.py --only embree,accuracy   some benchmarks only (others keep old results)
    python3 bench/run.py --report   no measuring: redraw charts and BENCHMARKS.md from the JSON

Benchmarks (each a separate command whose JSON is kept; see bench/README.md):
  embree     tests/bench/bench_embree_secondary: libkdrt vs Embree 3, primary and diffuse
             bounce rays, closest/any hit, 1 and 2 threads, build times, memory, agreement
  rays       tests/bench/bench_rays --json: batch API, Wald test, shadow rays, leak counts
  load       tests/bench/bench_load: .kdtree load (with verification) against the build
  progressive tests/bench/bench_progressive --json, when that program exists
  levelorder tests/bench/bench_level_order --json: primary rays densely and in a job frame's
             level order, libkdrt's tracers and Embree's (what the level order alone costs)
  render     bench/render.py: thread scaling per schedule and of progressive jobs, scene size
  accuracy   bench/accuracy.py: the speed-versus-accuracy measurements (bunny, showcase)
Whatever is missing (Embree, the job API, a program, a scene, FLIP) is skipped with a note that
ends up in BENCHMARKS.md."""

import argparse
import datetime
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import common  # noqa: E402

ROOT = common.ROOT
BUILD = common.BUILD
BIN = os.path.join(BUILD, "tests", "bench")

# Benchmark plans: (name, argv builder) per mode. Scenes are names from common.SCENE_FILES.
FULL = {
    "embree_outside": (["bunny", "dragon", "dragon-400k", "dragon-1600k"],
                       ["--size", "512", "--runs", "5", "--warmup", "1", "--builds", "3"]),
    "embree_inside": (["sibenik", "sponza"],
                      ["--size", "512", "--runs", "5", "--warmup", "1", "--builds", "3",
                       "--view", "inside"]),
    "rays": (["bunny", "dragon"], ["--size", "512", "--runs", "5", "--leaks", "30000"]),
    "load": (["bunny", "dragon", "sibenik", "showcase", "dragon-1600k"], ["-r", "10"]),
    "levelorder": (["bunny", "dragon-1600k"], ["--reps", "21", "--warmup", "2"]),
    "render": ["--threads-scenes", "bunny,showcase,dragon-1600k",
               "--size-scenes", "dragon,dragon-400k,dragon-1600k", "--size", "512",
               "--runs", "9", "--warmup", "1"],   # 9: the two-thread medians are the noisiest figures
    "accuracy": [("bunny", ["--size", "256", "--runs", "3"]),
                 ("showcase", ["--size", "128", "--runs", "3"])],
}
QUICK = {
    "embree_outside": (["bunny"], ["--size", "256", "--runs", "3", "--warmup", "1",
                                   "--builds", "1"]),
    "embree_inside": None,
    "rays": (["bunny"], ["--size", "256", "--runs", "3", "--leaks", "5000"]),
    "load": (["bunny"], ["-r", "5"]),
    "levelorder": (["bunny"], ["--reps", "5", "--warmup", "1"]),
    "render": ["--threads-scenes", "bunny", "--size-scenes", "dragon,dragon-400k",
               "--size", "256", "--runs", "3", "--warmup", "1"],
    "accuracy": [("bunny", ["--size", "128", "--runs", "2", "--quick"])],
}


def log(*m):
    print("bench:", *m, file=sys.stderr, flush=True)


def sh(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


def first_line(cmd):
    try:
        r = sh(cmd)
        return (r.stdout or r.stderr).strip().splitlines()[0]
    except (OSError, IndexError):
        return None


# ------------------------------------------------------------------------------------------
# Provenance


def machine():
    d = {"kernel": platform.release(), "python": platform.python_version()}
    info = {}
    for line in (sh(["lscpu"]).stdout or "").splitlines():
        k, _, v = line.partition(":")
        info[k.strip()] = v.strip()
    d["cpu_model"] = info.get("Model name")
    d["cpus"] = int(info["CPU(s)"]) if info.get("CPU(s)", "").isdigit() else os.cpu_count()
    d["threads_per_core"] = info.get("Thread(s) per core")
    d["hypervisor"] = info.get("Hypervisor vendor")
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemTotal:"):
                    d["memory_gib"] = round(int(line.split()[1]) / 1048576, 1)
    except OSError:
        pass
    cc = None
    try:
        with open(os.path.join(BUILD, "compile_commands.json")) as f:
            cc = shlex.split(json.load(f)[0]["command"])[0]
    except (OSError, ValueError, IndexError, KeyError):
        pass
    d["compiler"] = first_line([cc or "cc", "--version"])
    try:
        with open(os.path.join(BUILD, "meson-info", "intro-buildoptions.json")) as f:
            opts = {o["name"]: o["value"] for o in json.load(f)}
        d["buildtype"] = opts.get("buildtype")
        d["native"] = opts.get("native")
        d["embree_option"] = opts.get("embree")
    except (OSError, ValueError):
        pass
    d["embree_package"] = first_line(["dpkg-query", "-W", "-f", "${Version}\n", "libembree3-3"])
    from importlib import metadata

    for pkg in ("numpy", "matplotlib", "flip-evaluator"):
        try:
            d[pkg.replace("-", "_")] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            d[pkg.replace("-", "_")] = None
    d["omp_env"] = {k: v for k, v in os.environ.items() if k.startswith("OMP_")}
    return d


def git_state():
    rev = sh(["git", "-C", ROOT, "rev-parse", "HEAD"]).stdout.strip()
    status = sh(["git", "-C", ROOT, "status", "--porcelain", "--", "lib", "include",
                 "tests/bench", "bench", "bindings"]).stdout.splitlines()
    return {"commit": rev, "uncommitted_in_measured_sources": [s[3:] for s in status
                                                                if not s.startswith("??")],
            "untracked_in_measured_sources": [s[3:] for s in status if s.startswith("??")]}


def load_now():
    la = os.getloadavg()
    return {"loadavg_1_5_15": [round(x, 2) for x in la],
            "uptime": first_line(["uptime"])}


# ------------------------------------------------------------------------------------------
# Running one benchmark command


class Runner:
    def __init__(self, outdir, mode, machine_desc, git):
        self.outdir, self.mode, self.machine, self.git = outdir, mode, machine_desc, git
        self.notes = []

    def note(self, text):
        log("NOTE:", text)
        self.notes.append(text)

    def run(self, name, argv, parse, env=None):
        """Run argv, parse its stdout with parse(stdout), store the result as name.json."""
        before = load_now()
        t0 = time.time()
        log("%s: %s" % (name, " ".join(shlex.quote(x) for x in argv)))
        e = dict(os.environ)
        e.update(env or {})
        r = subprocess.run(argv, capture_output=True, text=True, cwd=ROOT, env=e)
        wall = time.time() - t0
        if r.returncode != 0:
            self.note("%s failed (exit %d): %s" % (name, r.returncode, r.stderr.strip()[-400:]))
            return None
        try:
            data = parse(r.stdout)
        except (ValueError, KeyError, IndexError) as exc:
            self.note("%s: output not understood (%s)" % (name, exc))
            return None
        doc = {"benchmark": name, "mode": self.mode,
               "command": " ".join(shlex.quote(x) for x in argv),
               "env": {k: v for k, v in (env or {}).items()},
               "cwd": ROOT, "git": self.git,
               "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
               "machine": self.machine, "load_before": before, "load_after": load_now(),
               "wall_s": round(wall, 2), "stderr_tail": r.stderr[-2000:], "result": data}
        with open(os.path.join(self.outdir, name + ".json"), "w") as f:
            json.dump(doc, f, indent=1)
            f.write("\n")
        log("%s: done in %.1f s" % (name, wall))
        return doc


def parse_load_table(text):
    """bench_load prints a Markdown table; keep its rows as records."""
    rows = [ln for ln in text.splitlines() if ln.startswith("|")]
    head = [h.strip() for h in rows[0].strip("|").split("|")]
    out = []
    for ln in rows[2:]:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        rec = dict(zip(head, cells))
        out.append({"scene": rec["scene"], "triangles": int(rec["triangles"]),
                    "build_s": float(rec["build s"]), "file_mib": float(rec["file MiB"]),
                    "save_s": float(rec["save s"]),
                    "load_ms_median": float(next(v for k, v in rec.items()
                                                 if k.startswith("load ms (median"))),
                    "load_ms_min": float(rec["load ms (min)"]),
                    "runs": int(next(k for k in rec if k.startswith("load ms (median"))
                                .split("of")[1].strip(" )"))})
    return out


# ------------------------------------------------------------------------------------------


def build():
    if not os.path.exists(os.path.join(BUILD, "build.ninja")):
        r = subprocess.run(["meson", "setup", BUILD, "--buildtype=release", "-Dembree=auto"],
                           cwd=ROOT)
        if r.returncode != 0:
            sys.exit("bench: meson setup failed")
    else:
        subprocess.run(["meson", "configure", BUILD, "--buildtype=release"], cwd=ROOT,
                       capture_output=True)
    r = subprocess.run(["ninja", "-C", BUILD], cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:
        print(r.stdout[-3000:], r.stderr[-2000:], file=sys.stderr)
        # Other people's half-written tests must not stop the benchmarks: build what we need.
        targets = ["lib/libkdrt.so", "tests/bench/bench_embree_secondary",
                   "tests/bench/bench_rays", "tests/bench/bench_load"]
        if os.path.exists(os.path.join(ROOT, "tests", "bench", "bench_progressive.c")):
            targets.append("tests/bench/bench_progressive")
        r = subprocess.run(["ninja", "-C", BUILD] + targets, cwd=ROOT)
        if r.returncode != 0:
            sys.exit("bench: the library or the benchmark programs do not build")


def ensure_python_packages():
    missing = []
    for mod, pkg in (("numpy", "numpy"), ("matplotlib", "matplotlib"),
                     ("flip_evaluator", "flip-evaluator")):
        try:
            __import__(mod)
        except ImportError:
            missing.append(pkg)
    if missing:
        log("installing %s with pip (bench/requirements.txt)" % " ".join(missing))
        subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "-r",
                        os.path.join(HERE, "requirements.txt")])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", help="comma-separated: embree,rays,load,progressive,levelorder,render,"
                    "accuracy")
    ap.add_argument("--report", action="store_true", help="only redraw charts and BENCHMARKS.md")
    ap.add_argument("--no-build", action="store_true")
    a = ap.parse_args()
    mode = "quick" if a.quick else "full"
    plan = QUICK if a.quick else FULL
    outdir = os.path.join(BUILD, "bench-quick") if a.quick else os.path.join(HERE, "results")
    imgdir = outdir if a.quick else os.path.join(ROOT, "docs", "img")
    mdpath = os.path.join(outdir, "BENCHMARKS.md") if a.quick else os.path.join(ROOT,
                                                                               "BENCHMARKS.md")
    only = set(a.only.split(",")) if a.only else None
    want = lambda n: only is None or n in only  # noqa: E731
    t_start = time.time()
    if not a.report:
        ensure_python_packages()
        if not a.no_build:
            build()
    os.makedirs(outdir, exist_ok=True)
    os.makedirs(imgdir, exist_ok=True)
    notes_path = os.path.join(outdir, "notes.json")
    if a.report:
        with open(notes_path) as f:
            prev = json.load(f)
        import report

        report.generate(outdir, imgdir, mdpath, prev)
        return
    runner = Runner(outdir, mode, machine(), git_state())
    py = sys.executable
    env = {"KDRT_LIBRARY": os.path.join(BUILD, "lib", "libkdrt.so"), "OMP_PROC_BIND": "false"}

    def scene_args(names):
        paths = []
        for n in names:
            p = common.scene_path(n)
            if os.path.exists(p):
                paths.append(p)
            else:
                runner.note("scene %s not found at %s: skipped" % (n, p))
        return paths

    embree_built = False
    try:
        with open(os.path.join(BUILD, "meson-logs", "meson-log.txt")) as f:
            embree_built = "Library embree3 found: YES" in f.read()
    except OSError:
        pass
    if not embree_built:
        runner.note("Embree 3 (libembree-dev) was not found at configure time: the Embree "
                    "comparison is skipped; only libkdrt's figures are reported")

    if want("embree"):
        for key in ("embree_outside", "embree_inside"):
            if plan.get(key):
                scenes, args = plan[key]
                paths = scene_args(scenes)
                if paths:
                    runner.run(key, [os.path.join(BIN, "bench_embree_secondary")] + args + paths,
                               json.loads)
    if want("rays") and plan.get("rays"):
        scenes, args = plan["rays"]
        runner.run("rays", [os.path.join(BIN, "bench_rays"), "--json"] + args + scene_args(scenes),
                   json.loads)
    if want("load") and plan.get("load"):
        scenes, args = plan["load"]
        runner.run("load", [os.path.join(BIN, "bench_load")] + args + scene_args(scenes),
                   parse_load_table)
    if want("progressive"):
        prog = os.path.join(BIN, "bench_progressive")
        if os.path.exists(prog):
            # 9 runs: the best of 3 swung by 0.3 either way on this shared host (make bench at
            # 8b81e32: bunny 2 threads 1.795, showcase 1 thread 0.717)
            args = ["--json"] + (["--quick"] if a.quick else ["--runs", "9"])
            runner.run("progressive", [prog] + args, json.loads)
        else:
            runner.note("tests/bench/bench_progressive is not built yet: its figures are "
                        "missing (bench/render.py still times progressive jobs)")
    if want("levelorder") and plan.get("levelorder"):
        scenes, args = plan["levelorder"]
        prog = os.path.join(BIN, "bench_level_order")
        paths = scene_args(scenes)
        if not os.path.exists(prog):
            runner.note("tests/bench/bench_level_order did not build: its figures are missing")
        elif paths:
            runner.run("levelorder", [prog, "--json"] + args + paths, json.loads)
    if want("render") and plan.get("render"):
        runner.run("render", [py, os.path.join(HERE, "render.py")] + plan["render"], json.loads,
                   env)
    if want("accuracy"):
        try:
            import flip_evaluator  # noqa: F401
        except ImportError:
            runner.note("flip-evaluator is not installed: FLIP is missing, MAE and PSNR only")
        for scene, args in plan["accuracy"]:
            runner.run("accuracy_" + scene, [py, os.path.join(HERE, "accuracy.py"), "--scene",
                                              scene] + args, json.loads, env)

    notes = {"mode": mode, "notes": runner.notes, "suite_wall_s": round(time.time() - t_start, 1),
             "command": "python3 bench/run.py" + (" --quick" if a.quick else "")
             + (" --only " + a.only if a.only else ""),
             "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
    if only is not None and os.path.exists(notes_path):
        with open(notes_path) as f:
            old = json.load(f)
        notes["previous_full_wall_s"] = old.get("suite_wall_s")
    with open(notes_path, "w") as f:
        json.dump(notes, f, indent=1)
        f.write("\n")
    import report

    report.generate(outdir, imgdir, mdpath, notes)
    log("suite finished in %.1f s; results in %s, BENCHMARKS at %s" % (
        time.time() - t_start, os.path.relpath(outdir, ROOT), os.path.relpath(mdpath, ROOT)))


if __name__ == "__main__":
    main()
