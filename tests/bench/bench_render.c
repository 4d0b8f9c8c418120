/* bench_render - frame time and Mrays/s of kdrt_render() at 512x512 (one point light, shadows,
 * reflections), for 1 and 2 threads and each OpenMP schedule, with speed-up S(P) = T(1)/T(P) and
 * efficiency E(P) = S(P)/P as the original design measured them (thesis ch. 4).
 *
 * usage: bench_render [--size N] [--frames N] [--threads-max P] [SCENE ...]
 *   SCENE: bunny, showcase, dragon-1600k or a path to an OBJ (default: the three named ones,
 *   from $KDRT_SCENES or ../shared/scenes). Scenes without materials (the bunny, the dragon) get
 *   a mirror floor (reflectivity 0.5) under them so that reflection rays are part of the load.
 *   The camera is fitted to the object's box (not the floor's), as in bench/render.py.
 *   The best of N frames is reported per configuration (the machine may be shared). */
#include "kdrt.h"

#include <math.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* CPU seconds of the whole process (all threads): on a shared machine, rays per CPU second
 * still measures the code while wall time measures the neighbours too. */
static double cpu_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static const char *scene_path(const char *name, char *buf, size_t size)
{
    const char *file = !strcmp(name, "bunny") ? "stanford-bunny.obj"
                     : !strcmp(name, "showcase") ? "showcase/showcase.obj.gz"
                     : !strcmp(name, "dragon-1600k") ? "dragon-1600k.obj.gz" : NULL;
    if (!file) return name;
    const char *dir = getenv("KDRT_SCENES");
    if (dir && *dir) snprintf(buf, size, "%s/%s", dir, file);
    else snprintf(buf, size, "%s/../shared/scenes/%s", getenv("KDRT_SOURCE_ROOT") ? getenv("KDRT_SOURCE_ROOT") : ".", file);
    return buf;
}

static int bench_scene(const char *name, uint32_t size, int frames, int pmax)
{
    char buf[4096];
    const char *path = scene_path(name, buf, sizeof buf);
    double t0 = now();
    kdrt_scene *scene = NULL;
    if (kdrt_scene_load(path, NULL, &scene) != KDRT_OK) {
        fprintf(stderr, "bench_render: %s: %s (skipped)\n", name, kdrt_last_error());
        return 0;
    }
    double t_load = now() - t0;
    kdrt_scene_info si;
    kdrt_scene_get_info(scene, &si);
    float lo[3], hi[3], c[3], ext = 0;
    memcpy(lo, si.bounds_min, sizeof lo);
    memcpy(hi, si.bounds_max, sizeof hi);
    for (int i = 0; i < 3; i++) {
        c[i] = 0.5f * (lo[i] + hi[i]);
        ext = fmaxf(ext, hi[i] - lo[i]);
    }
    if (si.material_count == 0) {
        kdrt_material m;
        kdrt_material_init(&m);
        m.illum = 3;
        m.diffuse[0] = m.diffuse[1] = m.diffuse[2] = 0.4f;
        m.specular[0] = m.specular[1] = m.specular[2] = 0.5f;
        m.reflectivity = 0.5f;
        uint32_t mi;
        kdrt_scene_add_material(scene, &m, "mirror-floor", &mi);
        float y = lo[1], r = ext;
        const float pos[12] = {c[0] - r, y, c[2] + r, c[0] + r, y, c[2] + r, c[0] + r, y, c[2] - r, c[0] - r, y, c[2] - r};
        const uint32_t idx[6] = {0, 1, 2, 0, 2, 3};
        kdrt_scene_add_mesh(scene, pos, 4, idx, 2, NULL, NULL, mi, NULL);
    }
    kdrt_light l;
    kdrt_light_init(&l);
    l.position[0] = c[0] + 0.6f * ext;
    l.position[1] = hi[1] + 0.8f * ext;
    l.position[2] = c[2] + 0.9f * ext;
    bool room = !strcmp(name, "showcase");   /* a closed room: camera and light go inside */
    if (room) {
        l.position[0] = 1.0f;
        l.position[1] = hi[1] - 0.5f;
        l.position[2] = 2.0f;
        /* the point light instead of the emissive panel (emissive triangles are area lights
         * whatever other lights the scene has): one light, as bench/common.py sets it up */
        for (uint32_t i = 0; i < si.material_count; i++) {
            kdrt_material m;
            if (kdrt_scene_get_material(scene, i, &m) == KDRT_OK &&
                (m.emission[0] > 0 || m.emission[1] > 0 || m.emission[2] > 0)) {
                m.emission[0] = m.emission[1] = m.emission[2] = 0.0f;
                kdrt_scene_set_material(scene, i, &m);
            }
        }
    }
    kdrt_scene_add_light(scene, &l, NULL);

    kdrt_tree *tree = NULL;
    t0 = now();
    if (kdrt_tree_build(scene, NULL, &tree) != KDRT_OK) {
        fprintf(stderr, "bench_render: %s: build failed: %s\n", name, kdrt_last_error());
        kdrt_scene_release(scene);
        return 1;
    }
    double t_build = now() - t0;
    const float eye[3] = {c[0] + 0.3f, c[1] + 0.35f, c[2] + 1.0f}, up[3] = {0, 1, 0};
    kdrt_camera *cam = NULL;
    if (room) {
        const float reye[3] = {0.0f, 0.55f * hi[1], 0.95f * hi[2]}, rat[3] = {0.0f, 0.3f * hi[1], 0.0f};
        kdrt_camera_create(reye, rat, up, 60, size, size, &cam);
    } else {
        /* fitted to the object's own box (lo, hi: read before the floor was added), as
         * bench/render.py frames it, so that the object fills the view */
        kdrt_camera_create(eye, c, up, 45, size, size, &cam);
        kdrt_camera_fit(cam, lo, hi);
    }
    kdrt_scene_release(scene);
    printf("\n%s: %llu triangles, load %.2f s, build %.2f s, %ux%u\n", name,
           (unsigned long long)si.triangle_count, t_load, t_build, size, size);
    printf("%-8s %3s %10s %8s %9s %8s %6s %10s %12s\n", "schedule", "P", "frame ms", "fps", "Mrays/s", "S(P)",
           "E(P)", "cpu ms", "Mrays/cpu-s");

    float *img = malloc((size_t)size * size * 3 * sizeof(float));
    const char *names[3] = {"static", "dynamic", "guided"};
    for (int sch = 0; sch < 3; sch++) {
        double t1 = 0;
        for (int p = 1; p <= pmax; p++) {
            kdrt_render_options o;
            kdrt_render_options_init(&o);
            o.threads = p;
            o.schedule = sch;
            double best = INFINITY, mrays = 0, cpu = INFINITY;
            kdrt_render_stats st;
            kdrt_render(tree, cam, &o, img, &st);   /* warm-up (thread pool, caches) */
            for (int f = 0; f < frames; f++) {
                double c0 = cpu_now();
                kdrt_render(tree, cam, &o, img, &st);
                cpu = fmin(cpu, cpu_now() - c0);
                if (st.seconds < best) {
                    best = st.seconds;
                    mrays = st.mrays_per_second;
                }
            }
            if (p == 1) t1 = best;
            double sp = t1 / best;
            double rays = mrays * best;   /* Mrays per frame */
            printf("%-8s %3d %10.2f %8.1f %9.2f %8.3f %6.3f %10.2f %12.2f\n", names[sch], p, best * 1e3, 1.0 / best,
                   mrays, sp, sp / p, cpu * 1e3, rays / cpu);
            if (sch == 0 && p == 1)
                printf("  rays/frame: primary %llu, shadow %llu, reflection %llu, refraction %llu\n",
                       (unsigned long long)st.primary_rays, (unsigned long long)st.shadow_rays,
                       (unsigned long long)st.reflection_rays, (unsigned long long)st.refraction_rays);
        }
    }
    free(img);
    kdrt_camera_release(cam);
    kdrt_tree_release(tree);
    return 0;
}

int main(int argc, char **argv)
{
    uint32_t size = 512;
    int frames = 5, pmax = 2, first = 1;
    while (first < argc && argv[first][0] == '-') {
        if (!strcmp(argv[first], "--size") && first + 1 < argc) size = (uint32_t)atoi(argv[++first]);
        else if (!strcmp(argv[first], "--frames") && first + 1 < argc) frames = atoi(argv[++first]);
        else if (!strcmp(argv[first], "--threads-max") && first + 1 < argc) pmax = atoi(argv[++first]);
        else {
            fprintf(stderr, "usage: bench_render [--size N] [--frames N] [--threads-max P] [SCENE ...]\n");
            return 1;
        }
        first++;
    }
    if (size < 1 || frames < 1 || pmax < 1) return 1;
    const char *defaults[] = {"bunny", "showcase", "dragon-1600k"};
    int rc = 0;
    if (first >= argc)
        for (int i = 0; i < 3; i++) rc |= bench_scene(defaults[i], size, frames, pmax);
    for (int i = first; i < argc; i++) rc |= bench_scene(argv[i], size, frames, pmax);
    return rc;
}
