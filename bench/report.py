"""The generated section of BENCHMARKS.md: tables built only from the JSON results that
bench/run.py stored (and the charts bench/chart.py draws from the same files). Everything between
the markers is rewritten on every run; the text outside them is kept as it is."""

import os
import statistics

import chart

BEGIN = "<!-- BEGIN GENERATED -->"
END = "<!-- END GENERATED -->"
IMGREL = "docs/img"


def med(xs):
    return statistics.median(xs)


def fmt(x, nd=2):
    if x is None:
        return "–"
    if isinstance(x, float) and (x != x):
        return "–"
    return ("%%.%df" % nd) % x


def spread(vals, nd=2, scale=1.0):
    """'median [min–max]' of a list."""
    xs = sorted(v * scale for v in vals)
    return "%s [%s–%s]" % (fmt(med(xs), nd), fmt(xs[0], nd), fmt(xs[-1], nd))


def summ(s, nd=3, scale=1.0):
    if not s:
        return "–"
    return "%s [%s–%s]" % (fmt(s["median"] * scale, nd), fmt(s["min"] * scale, nd),
                           fmt(s["max"] * scale, nd))


def table(head, rows):
    out = ["| " + " | ".join(head) + " |",
           "|" + "|".join("---" if i == 0 else "---:" for i in range(len(head))) + "|"]
    for r in rows:
        out.append("| " + " | ".join(str(c) for c in r) + " |")
    return "\n".join(out)


def provenance(doc):
    m = doc["machine"]
    return ("`%s` — %s, commit `%s`, load average before/after %s / %s, %.0f s" % (
        doc["command"].replace(doc["cwd"] + "/", ""), doc["date"], doc["git"]["commit"][:10],
        "/".join(str(x) for x in doc["load_before"]["loadavg_1_5_15"]),
        "/".join(str(x) for x in doc["load_after"]["loadavg_1_5_15"]), doc["wall_s"]))


def mrays(count, secs):
    return [count / s / 1e6 for s in secs]


def embree_sections(docs, lines):
    scenes = []
    for key in ("embree_outside", "embree_inside"):
        if key in docs:
            scenes += [(key, s) for s in docs[key]["result"]]
    if not scenes:
        lines.append("_No libkdrt/Embree comparison in this run._\n")
        return
    have_em = any(s["embree"] for _, s in scenes)
    lines.append("### Ray queries: libkdrt vs Embree %s\n" % (
        _embree_version(scenes) if have_em else "(Embree not available: libkdrt only)"))
    lines.append("Mrays/s, median [min–max] over the timed runs; ratio = libkdrt/Embree of the "
                 "medians. libkdrt: `kdrt_tree_intersect`/`kdrt_tree_occluded`, Embree: "
                 "`rtcIntersect1`/`rtcOccluded1` (BVH build quality high), the same rays in the "
                 "same OpenMP loop, alternating which goes first.\n")
    for key in ("embree_outside", "embree_inside"):
        if key in docs:
            lines.append("Command: " + provenance(docs[key]) + "\n")
    rows = []
    for _, s in scenes:
        for st in s["sets"]:
            for q in st["queries"]:
                row = [s["scene"], "%s (%s)" % (st["rays"], format(st["count"], ",")), q["query"]]
                for t in q["threads"]:
                    k = mrays(st["count"], t["kdrt_s"])
                    row.append(spread(k))
                    if "embree_s" in t:
                        e = mrays(st["count"], t["embree_s"])
                        row += [spread(e), fmt(med(k) / med(e), 3)]
                    else:
                        row += ["–", "–"]
                rows.append(row)
    P = max(len(q["threads"]) for _, s in scenes for st in s["sets"] for q in st["queries"])
    head = ["scene", "rays", "query"]
    for p in range(1, P + 1):
        head += ["libkdrt %dT" % p, "Embree %dT" % p, "ratio %dT" % p]
    lines.append(table(head, rows) + "\n")

    lines.append("### Build time and memory\n")
    lines.append("Build: seconds, median [min–max] of the timed builds on %d threads "
                 "(libkdrt SAH kD-tree with default options; Embree `RTC_BUILD_QUALITY_HIGH`). "
                 "Memory: libkdrt `kdrt_tree_stats.bytes` (nodes, leaf lists, triangle data); "
                 "Embree: bytes its memory monitor holds after the commit minus its copies of "
                 "the vertex and index buffers, which are listed apart.\n" % scenes[0][1]["threads"])
    load = {r["scene"]: r for r in (docs.get("load") or {}).get("result", [])}
    rows = []
    for _, s in scenes:
        kb = s["kdrt_build_s"]
        eb = s.get("embree_build_s")
        n = s["triangles"]
        ld = load.get(s["scene"])
        rows.append([s["scene"], format(n, ","), spread(kb, 3), spread(eb, 3) if eb else "–",
                     fmt(med(kb) / med(eb), 2) if eb else "–", fmt(s["kdrt_bytes"] / n, 1),
                     fmt(s["embree_bytes"] / n, 1) if eb else "–",
                     fmt(s["embree_bytes_buffers"] / n, 1) if eb else "–",
                     fmt(ld["load_ms_median"], 1) if ld else "–",
                     fmt(1e3 * med(eb) / ld["load_ms_median"], 1) if ld and eb else "–"])
    lines.append(table(["scene", "triangles", "libkdrt build s", "Embree build s",
                        "build ratio", "libkdrt B/tri", "Embree BVH B/tri",
                        "Embree buffers B/tri", ".kdtree load ms", "Embree build / load"],
                       rows) + "\n")
    if "load" in docs:
        lines.append("`.kdtree` load (mmap, every checksum and structural check; page cache warm) "
                     "from " + provenance(docs["load"]) + "; median of %d loads.\n"
                     % docs["load"]["result"][0]["runs"])
        lines.append(table(["scene", "triangles", "build s (1 run)", "file MiB", "save s",
                            "load ms median", "load ms min", "build / load"],
                           [[r["scene"], format(r["triangles"], ","), fmt(r["build_s"], 2),
                             fmt(r["file_mib"], 1), fmt(r["save_s"], 3),
                             fmt(r["load_ms_median"], 1), fmt(r["load_ms_min"], 1),
                             fmt(r["build_s"] / (r["load_ms_median"] / 1e3), 0)]
                            for r in docs["load"]["result"]]) + "\n")

    if have_em:
        lines.append("### Hit agreement with Embree\n")
        lines.append("Closest hit: same hit/miss, same triangle, t within 1e-5 relative; any hit: "
                     "same occluded flag. Rays where the two differ are re-traced in double "
                     "precision against every triangle (as many as the brute-force budget allows: "
                     "'judged'); a tracer is right when its hit/miss matches and its triangle is "
                     "hit at the true closest t (within 1e-5), so either triangle of a tie on a "
                     "shared edge counts as right.\n")
        rows = []
        for _, s in scenes:
            for st in s["sets"]:
                for q in st["queries"]:
                    if "same_hit" not in q:
                        continue
                    n = st["count"]
                    rows.append([s["scene"], st["rays"], q["query"], format(n, ","),
                                 fmt(100.0 * q["same_hit"] / n, 3),
                                 fmt(100.0 * q["same_prim"] / max(1, q["kdrt_hits"]), 3)
                                 if "same_prim" in q else "–",
                                 fmt(100.0 * q["same_t"] / max(1, q["kdrt_hits"]), 3)
                                 if "same_t" in q else "–",
                                 q["disagree"], q["judged"], q["kdrt_right"], q["embree_right"],
                                 q["both_right"], q["neither_right"]])
        lines.append(table(["scene", "rays", "query", "rays", "same hit/miss %",
                            "same triangle % (of hits)", "t within 1e-5 % (of hits)",
                            "disagree", "judged", "only libkdrt right", "only Embree right",
                            "both right", "neither right"], rows) + "\n")


def _embree_version(scenes):
    v = next((s["embree_version"] for _, s in scenes if s.get("embree_version")), 0)
    return "%d.%d.%d" % (v // 10000, v // 100 % 100, v % 100) if v else "3"


def rays_section(docs, lines):
    if "rays" not in docs:
        return
    d = docs["rays"]
    lines.append("### bench_rays: batch API, Wald's test, shadow rays and leaks\n")
    lines.append("From " + provenance(d) + ". bench_rays reports the median of its runs only "
                 "(no spread). Shadow rays go from the primary hits to a point light (any hit). "
                 "Leaks: rays aimed exactly at vertices and shared edges of the mesh that "
                 "miss or pass through; vertices on an open boundary (the bunny's holes) and edges "
                 "ending at one are not aimed at, so only the closed part counts.\n")
    rows = []
    for s in d["result"]:
        for t in s["tracers"]:
            rows.append([s["scene"], t["name"], fmt(t["closest_mrays"][0]),
                         fmt(t["closest_mrays"][-1]), fmt(t["any_mrays"][0]),
                         fmt(t["any_mrays"][-1]), "%d / %d" % (t["leaks"], s["leak_rays"])])
    lines.append(table(["scene", "tracer", "closest 1T Mrays/s", "closest 2T", "shadow 1T",
                        "shadow 2T", "leaks"], rows) + "\n")


def progressive_table(doc, lines):
    """bench_progressive's CPU-time comparison and its overhead-free estimate
    (tests/bench/bench_progressive.c, bound_of): the job's CPU time if every level cost, per pixel,
    what a one-shot render with the level's ray spacing costs."""
    res = (doc.get("result") or {}).get("results") or []
    if not res:
        return
    lines.append("Process CPU time of a whole job (no callback; with a callback every level is "
                 "also interpolated) against the one-shot render, best of the runs. The "
                 "overhead-free estimate prices each level's pixels at the one-shot CPU cost per "
                 "pixel of an image with the level's ray spacing (1 thread, same view, less the "
                 "cost of a 1 x 1 frame):\n")
    rows = []
    for r in res:
        rows.append([r["scene"], "%dx%d" % (r["width"], r["height"]), r["threads"],
                     fmt(r["oneshot_cpu_best_seconds"] * 1e3, 1),
                     fmt(r["full_quality_cpu_best_seconds"] * 1e3, 1),
                     fmt(r["full_over_oneshot_cpu_best"], 3),
                     fmt(r["full_callback_over_oneshot_cpu_best"], 3),
                     fmt(r.get("full_over_oneshot_bound"), 3) if r.get("full_over_oneshot_bound") else "–",
                     fmt(r["first_image_seconds"] * 1e3, 2)])
    lines.append(table(["scene", "size", "P", "one-shot CPU ms", "job CPU ms", "job / one-shot",
                        "with callback / one-shot", "overhead-free estimate",
                        "first image ms (median)"], rows) + "\n")
    r0 = res[0]
    if r0.get("levels") and "oneshot_cpu_ns_per_pixel" in r0["levels"][0]:
        lines.append("CPU ns per pixel, job level (%s, %d thread%s) against a one-shot render with "
                     "the same ray spacing:\n" % (r0["scene"], r0["threads"],
                                                   "" if r0["threads"] == 1 else "s"))
        rows = []
        for lv in r0["levels"]:
            job_ns = lv["cpu_seconds"] * 1e9 / lv["pixels"] if lv["pixels"] else 0.0
            rows.append([lv["spacing"], lv["pixels"], fmt(job_ns, 0),
                         fmt(lv["oneshot_cpu_ns_per_pixel"], 0)])
        lines.append(table(["spacing", "pixels", "job ns/px", "one-shot ns/px"], rows) + "\n")


def levelorder_section(docs, lines):
    """bench_level_order: the same primary rays, and their shadow rays, traced densely and in a job
    frame's level order, by libkdrt's tracers and Embree's (tests/bench/bench_level_order.c)."""
    doc = docs.get("levelorder")
    res = (doc or {}).get("result") or []
    if not res:
        return
    lines.append("### bench_level_order\n")
    lines.append("From " + provenance(doc) + "; raw JSON in `bench/results/levelorder.json`.\n")
    lines.append("Primary rays (closest hit, no shading) of bench_progressive's view, one "
                 "thread: the same %d rays traced densely (`kdrt_render()`'s 4 x 4 packets) and "
                 "in a job frame's level order (levels 32 ... 1, the job's packets of 16). "
                 "Nanoseconds per ray, minimum of the runs with the median in brackets; level / "
                 "dense is the ratio of the minima. \"Same hits\": every ray hit the same triangle "
                 "at the same t, bit for bit, in both orders. This is the part of a job frame's "
                 "extra cost (bench_progressive) that the ray order alone causes, and whether a "
                 "production tracer pays it too. \"Same triangles as K1\": libkdrt's packets "
                 "and batch found the triangles its single rays found (Embree's are its own):\n"
                 % res[0]["rays"])
    rows = []
    for r in res:
        for t in r["tracers"]:
            rows.append([r["scene"], t["tracer"],
                         "%s [%s]" % (fmt(t["dense_ns_min"], 1), fmt(t["dense_ns_median"], 1)),
                         "%s [%s]" % (fmt(t["level_ns_min"], 1), fmt(t["level_ns_median"], 1)),
                         fmt(t["level_ns_min"] / t["dense_ns_min"], 3),
                         "yes" if t["same_hits"] else "**no**",
                         {True: "yes", False: "**no**"}.get(t.get("same_triangles_as_k1"), "–")])
    lines.append(table(["scene", "tracer", "dense ns/ray", "level order ns/ray", "level / dense",
                        "same hits", "same triangles as K1"], rows) + "\n")
    lines.append("Rays that hit the mesh, of the %d: %s (the others miss it); runs: %d after %d "
                 "warm-up.\n" % (res[0]["rays"], ", ".join("%s %d" % (r["scene"], r["hit_rays"])
                                                         for r in res), res[0]["reps"], res[0]["warmup"]))
    srows = []
    for r in res:
        for t in r.get("shadow_tracers") or []:
            srows.append([r["scene"], t["tracer"],
                          "%s [%s]" % (fmt(t["dense_ns_min"], 1), fmt(t["dense_ns_median"], 1)),
                          "%s [%s]" % (fmt(t["level_ns_min"], 1), fmt(t["level_ns_median"], 1)),
                          fmt(t["level_ns_min"] / t["dense_ns_min"], 3) if t["dense_ns_min"] else "–",
                          "yes" if t["same_hits"] else "**no**", "yes" if t["same_as_k1"] else "**no**"])
    if srows:
        lines.append("The shadow rays of those hits (any hit, towards the headlight `kdrt_render()` "
                     "puts in a scene without lights; only where the hit faces the eye and the light), "
                     "in the same two orders, in their primary rays' packets: %s shadow rays. \"Same "
                     "answers\": every shadow ray was occluded or not alike in both orders; \"as K1\": "
                     "the same answers as libkdrt's single rays (dense order):\n"
                     % ", ".join("%s %d" % (r["scene"], r["shadow_rays"]) for r in res if "shadow_rays" in r))
        lines.append(table(["scene", "tracer", "dense ns/ray", "level order ns/ray", "level / dense",
                            "same answers", "as K1"], srows) + "\n")


def render_sections(docs, lines):
    rd = docs.get("render")
    if not rd:
        lines.append("_No render timings in this run._\n")
        return
    res = rd["result"]
    lines.append("### Scaling with scene size\n")
    lines.append("Frame time of `kdrt_render` at %dx%d on %d threads, the same camera for all "
                 "three dragons (fitted to dragon.obj's box), one point light, shadows, a mirror "
                 "floor; median [min–max] of %d runs after %d warm-up. Time per ray from "
                 "bench_embree_secondary (closest hit, 1 thread). From %s.\n" % (
                     res["size"], res["size"], res["threads_max"], res["runs"], res["warmup"],
                     provenance(rd)))
    em = chart._embree_by_scene(docs)
    rows = []
    for p in res["size_scaling"]:
        e = em.get(p["file"])
        pk = chart.per_ray_us(e, "primary", "closest", 1, "kdrt") if e else None
        pe = chart.per_ray_us(e, "primary", "closest", 1, "embree") if e else None
        sk = chart.per_ray_us(e, "secondary", "closest", 1, "kdrt") if e else None
        se = chart.per_ray_us(e, "secondary", "closest", 1, "embree") if e else None
        rows.append([p["scene"], format(p["triangles"], ","), summ(p["seconds"], 4),
                     fmt(p["mrays_per_s"], 2), fmt(pk[0], 3) if pk else "–",
                     fmt(pe[0], 3) if pe else "–", fmt(sk[0], 3) if sk else "–",
                     fmt(se[0], 3) if se else "–"])
    lines.append(table(["scene", "triangles", "frame s", "Mrays/s", "libkdrt µs/primary ray",
                        "Embree µs/primary ray", "libkdrt µs/bounce ray",
                        "Embree µs/bounce ray"], rows) + "\n")
    lines.append("![scaling with scene size](%s/scaling_scene_size.png)\n" % IMGREL)

    lines.append("### Thread scaling\n")
    lines.append("`kdrt_render` at %dx%d, per OpenMP schedule; S(P) = T(1)/T(P), E(P) = S(P)/P "
                 "from the medians of %d interleaved runs. Each run renders two frames back to "
                 "back after a pause: the second is the frame time (frames that follow each "
                 "other, as in an animation or a viewer); the first, with OpenMP's threads asleep "
                 "after the pause, is listed as \"after idle\". Frame times in ms, median "
                 "[min–max].\n" % (res["size"], res["size"], res["runs"]))
    rows = []
    for s in res["thread_scaling"]:
        for c in s["configs"]:
            ai = c.get("after_idle_seconds")
            rows.append([s["scene"], c["schedule"], c["threads"], summ(c["seconds"], 1, 1e3),
                         fmt(1.0 / c["seconds"]["median"], 1), fmt(c["mrays_per_s"], 2),
                         fmt(c["speedup"], 3), fmt(c["efficiency"], 3),
                         summ(ai, 1, 1e3) if ai else "–",
                         fmt(c["after_idle_efficiency"], 3) if ai else "–"])
    lines.append(table(["scene", "schedule", "P", "frame ms", "fps", "Mrays/s", "S(P)", "E(P)",
                        "after idle ms", "E(P) after idle"], rows) + "\n")
    pj = [(s, s["progressive"]) for s in res["thread_scaling"] if s.get("progressive")]
    if pj:
        lines.append("Progressive jobs (`kdrt_job`, grid spacing 32 → 1, bilinear "
                     "interpolation, frames restarted on one job), against the one-shot "
                     "`kdrt_render` of the same frame run alternately with it. \"final / "
                     "one-shot\" divides the two medians; \"paired\" is the median over the runs "
                     "of each job frame's time over the one-shot render that followed it, with "
                     "its range. The targets are checked on the paired ratio: this host's speed "
                     "changes between runs (some minutes it runs about 1.5 times faster), and a "
                     "pair shares it more often than the two medians do:\n")
        rows = []
        for s, jobs in pj:
            for j in jobs:
                bal = j["levels"][-1]["balance"]
                rows.append([s["scene"], j["threads"], summ(j["first_image_s"], 2, 1e3),
                             summ(j["final_s"], 1, 1e3), summ(j["oneshot_s"], 1, 1e3),
                             fmt(j["final_over_oneshot"], 3),
                             summ(j["final_over_oneshot_paired"], 3) if "final_over_oneshot_paired" in j
                             else "–", fmt(j["speedup"], 3),
                             fmt(j["efficiency"], 3), fmt(bal["median"], 3)])
        lines.append(table(["scene", "P", "first image ms", "final ms", "one-shot ms",
                            "final / one-shot", "paired", "S(P)", "E(P)",
                            "balance of last level (busiest/mean)"], rows) + "\n")
        lines.append("Time to each level (ms, median), %d threads:\n" % res["threads_max"])
        rows = []
        for s, jobs in pj:
            j = jobs[-1]
            rows.append([s["scene"]] + ["%s" % fmt(lv["seconds"]["median"] * 1e3, 2)
                                        for lv in j["levels"]])
        sp = [str(lv["spacing"]) for lv in pj[0][1][-1]["levels"]]
        lines.append(table(["scene"] + ["spacing " + x for x in sp], rows) + "\n")
    else:
        lines.append("_Progressive jobs: the library has no kdrt_job API in this run._\n")
    lines.append("![thread scaling](%s/thread_scaling.png)\n" % IMGREL)


def accuracy_section(docs, lines):
    acc = [d for n, d in sorted(docs.items()) if n.startswith("accuracy_")]
    if not acc:
        lines.append("_No accuracy measurements in this run._\n")
        return
    lines.append("### Speed versus accuracy\n")
    lines.append("![speed versus accuracy](%s/speed_vs_accuracy.png)\n" % IMGREL)
    lines.append("Error of each image against a uniform 16×16 stratified render of the same "
                 "frame, on the displayed values (clamped, sRGB-encoded): MAE, PSNR (dB) and "
                 "FLIP (LDR). Camera rays = primary + supersample rays (exact counts); rays = all "
                 "rays including shadow and reflection rays; seconds: median [min–max].\n")
    for d in acc:
        r = d["result"]
        lines.append("**%s** %dx%d, %d threads — %s\n" % (
            r["scene"]["scene"], r["size"][0], r["size"][1], r["threads"], provenance(d)))
        rows = []
        for p in r["points"]:
            rows.append([p["method"], p["param"], format(p["camera_rays"], ","),
                         format(p["rays"], ","), summ(p["seconds"], 4), fmt(p["mae"], 5),
                         fmt(p["psnr"], 2), fmt(p.get("flip"), 4)])
        ref = r["reference"]
        rows.append(["reference", "uniform %dx%d" % (ref["grid"], ref["grid"]),
                     format(ref["camera_rays"], ","), format(ref["rays"], ","),
                     fmt(ref["seconds"], 3), "0", "∞", "0"])
        lines.append(table(["method", "parameter", "camera rays", "rays", "seconds", "MAE",
                            "PSNR", "FLIP"], rows) + "\n")


def targets_section(docs, lines):
    """The issues' targets, checked against the numbers above (no judgement typed by hand)."""
    rows = []
    em = chart._embree_by_scene(docs)
    for name, s in em.items():
        if not s["embree"]:
            continue
        for st in s["sets"]:
            if st["rays"] != "primary":
                continue
            q = next(q for q in st["queries"] if q["query"] == "closest")
            for t in q["threads"]:
                r = med(t["embree_s"]) / med(t["kdrt_s"])
                rows.append(["issue 3: closest-hit ≥ 0.5 × Embree rtcIntersect1", "%s, %dT" % (
                    name, t["threads"]), fmt(r, 3), "met" if r >= 0.5 else "not met"])
    s = em.get("dragon-1600k.obj.gz")
    if s:
        b = med(s["kdrt_build_s"])
        rows.append(["issue 3: dragon-1600k build < 4 s on %d threads" % s["kdrt_build_threads"],
                     "dragon-1600k", fmt(b, 2) + " s", "met" if b < 4 else "not met"])
    rd = docs.get("render")
    if rd:
        res = rd["result"]
        P = res["threads_max"]
        for sc in res["thread_scaling"]:
            for c in sc["configs"]:
                if c["threads"] == P and P > 1:
                    rows.append(["issue 5: E(%d) ≥ 0.95" % P, "%s, %s" % (sc["scene"],
                                                                          c["schedule"]),
                                 fmt(c["efficiency"], 3),
                                 "met" if c["efficiency"] >= 0.95 else "not met"])
            if sc["scene"] == "bunny" and res["size"] == 512:
                c = next(c for c in sc["configs"] if c["threads"] == P
                         and c["schedule"] == "dynamic")
                fps = 1.0 / c["seconds"]["median"]
                rows.append(["issue 5: bunny 512² ≥ 30 fps on %d threads" % P, "bunny, dynamic",
                             fmt(fps, 1) + " fps", "met" if fps >= 30 else "not met"])
            for j in sc.get("progressive") or []:
                if j["threads"] != P:
                    continue
                f = j["first_image_s"]["median"] * 1e3
                if res["size"] == 512:
                    rows.append(["issue 6: first image ≤ 5 ms at 512²", sc["scene"],
                                 fmt(f, 2) + " ms", "met" if f <= 5 else "not met"])
                paired = "final_over_oneshot_paired" in j
                ratio = j["final_over_oneshot_paired"]["median"] if paired else j["final_over_oneshot"]
                rows.append(["issue 6: full quality ≤ 1.10 × one-shot" + (" (paired)" if paired else ""),
                             sc["scene"], fmt(ratio, 3), "met" if ratio <= 1.10 else "not met"])
    if rows:
        lines.append("### Targets of the issues, checked against this run\n")
        lines.append(table(["target", "case", "measured", "verdict"], rows) + "\n")


def generate(outdir, imgdir, mdpath, notes):
    global IMGREL
    IMGREL = os.path.relpath(imgdir, os.path.dirname(os.path.abspath(mdpath)))
    docs = chart.load_results(outdir)
    charts = chart.draw_all(outdir, imgdir)
    lines = [BEGIN, ""]
    lines.append("_Generated by `%s` on %s; do not edit between the markers._\n" % (
        notes.get("command", "python3 bench/run.py"), notes.get("date", "?")))
    any_doc = next(iter(docs.values()), None)
    if any_doc:
        m = any_doc["machine"]
        lines.append("**Machine:** %s, %s CPUs (%s thread(s) per core%s), %s GiB; %s; %s build%s; "
                     "Embree package %s; Python %s, numpy %s, matplotlib %s, flip-evaluator %s.\n"
                     % (m.get("cpu_model"), m.get("cpus"), m.get("threads_per_core"),
                        ", %s guest" % m["hypervisor"] if m.get("hypervisor") else "",
                        m.get("memory_gib"), m.get("compiler"), m.get("buildtype"),
                        " -march=native" if m.get("native") else "", m.get("embree_package"),
                        m.get("python"), m.get("numpy"), m.get("matplotlib"),
                        m.get("flip_evaluator")))
        g = any_doc["git"]
        lines.append("**Commit:** `%s`%s.\n" % (g["commit"], (
            "; the working tree had uncommitted changes in %d measured source file(s) (%s): "
            "other engineers work in the same tree" % (
                len(g["uncommitted_in_measured_sources"]),
                ", ".join(g["uncommitted_in_measured_sources"][:8])))
            if g["uncommitted_in_measured_sources"] else ""))
        loads = [d["load_before"]["loadavg_1_5_15"][0] for d in docs.values()]
        lines.append("**Load:** the 1-minute load average at the start of each benchmark ranged "
                     "from %.2f to %.2f on %s CPUs. %s\n" % (
                         min(loads), max(loads), m.get("cpus"),
                         "The machine was shared with other work during this run, so the "
                         "timings are noisy, and two-thread figures in particular understate "
                         "what an idle machine gives; the spreads show how much."
                         if max(loads) > 1.5 else "The machine was close to idle."))
    lines.append("**Suite wall time:** %s s (%s mode).\n" % (notes.get("suite_wall_s"),
                                                              notes.get("mode")))
    if notes.get("notes"):
        lines.append("**Skipped or missing in this run:**\n")
        lines += ["- " + n for n in notes["notes"]]
        lines.append("")
    targets_section(docs, lines)
    accuracy_section(docs, lines)
    embree_sections(docs, lines)
    rays_section(docs, lines)
    render_sections(docs, lines)
    if "progressive" in docs:
        lines.append("### bench_progressive\n")
        lines.append("From " + provenance(docs["progressive"]) + "; raw JSON in "
                     "`bench/results/progressive.json`.\n")
        progressive_table(docs["progressive"], lines)
    levelorder_section(docs, lines)
    lines.append("Charts: " + ", ".join("`%s`" % os.path.relpath(v, os.path.dirname(mdpath))
                                        for v in charts.values() if v) + ".\n")
    lines.append(END)
    block = "\n".join(lines) + "\n"
    if os.path.exists(mdpath):
        with open(mdpath) as f:
            text = f.read()
    else:
        text = "# Benchmarks\n\n" + BEGIN + "\n" + END + "\n"
    if BEGIN in text and END in text:
        text = text[:text.index(BEGIN)] + block + text[text.index(END) + len(END) + 1:]
    else:
        text = text.rstrip("\n") + "\n\n" + block
    with open(mdpath, "w") as f:
        f.write(text)
