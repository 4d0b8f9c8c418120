/* profile_frame.c - one frame for valgrind: a progressive job frame (kdrt_job_start .. wait) or
 * a one-shot kdrt_render() of the view bench_progressive uses (512 x 512, eye on the box
 * centre + (0, 0.35, 1), camera fitted to the scene), on one thread. With callgrind's
 * --collect-atstart=no --toggle-collect=worker_main (job) or --toggle-collect=kdrt_render
 * (one-shot) only the frame is counted, not the load and the build; docs/progressive-cost.md
 * compares the two this way. Prints the frame's traced pixels and primary rays.
 *
 * usage: profile_frame job|oneshot SCENE [GRID_SPACING=32]
 * Run from the build directory, e.g. ./tests/bench/profile_frame job ../../shared/scenes/stanford-bunny.obj */
#include "kdrt.h"

#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { SIZE = 512 };

static int fail(const char *what)
{
    fprintf(stderr, "profile_frame: %s: %s\n", what, kdrt_last_error());
    return 1;
}

int main(int argc, char **argv)
{
    if (argc < 3 || (strcmp(argv[1], "job") != 0 && strcmp(argv[1], "oneshot") != 0)) {
        fprintf(stderr, "usage: profile_frame job|oneshot SCENE [GRID_SPACING=32]\n");
        return 2;
    }
    const bool job_mode = strcmp(argv[1], "job") == 0;
    kdrt_scene *scene = NULL;
    kdrt_tree *tree = NULL;
    if (kdrt_scene_load(argv[2], NULL, &scene) != KDRT_OK) return fail("load");
    if (kdrt_tree_build(scene, NULL, &tree) != KDRT_OK) return fail("build");
    kdrt_scene_info si;
    kdrt_scene_get_info(scene, &si);
    float c[3], eye[3], up[3] = {0, 1, 0}, d[3] = {0, 0.35f, 1};
    for (int i = 0; i < 3; i++) {
        c[i] = 0.5f * (si.bounds_min[i] + si.bounds_max[i]);
        eye[i] = c[i] + d[i];
    }
    kdrt_camera *cam = NULL;
    if (kdrt_camera_create(eye, c, up, 45.0f, SIZE, SIZE, &cam) != KDRT_OK) return fail("camera");
    kdrt_camera_fit_scene(cam, scene);
    kdrt_job_options o;
    kdrt_job_options_init(&o);
    o.render.threads = 1;
    if (argc > 3) o.grid_spacing = (uint32_t)strtoul(argv[3], NULL, 10);
    int rc = 0;
    if (job_mode) {
        kdrt_job *job = NULL;
        kdrt_job_stats st;
        if (kdrt_job_start(tree, cam, &o, NULL, NULL, &job) != KDRT_OK || kdrt_job_wait(job) != KDRT_OK ||
            kdrt_job_get_stats(job, &st) != KDRT_OK)
            rc = fail("job");
        else
            printf("job frame: %u levels, %llu pixels traced, %llu primary rays\n", st.level_count,
                   (unsigned long long)st.pixels_traced, (unsigned long long)st.render.primary_rays);
        kdrt_job_destroy(job);
    } else {
        float *img = malloc((size_t)SIZE * SIZE * 3 * sizeof(float));
        kdrt_render_stats rs;
        if (!img || kdrt_render(tree, cam, &o.render, img, &rs) != KDRT_OK)
            rc = fail("render");
        else
            printf("one-shot frame: %llu primary rays\n", (unsigned long long)rs.primary_rays);
        free(img);
    }
    kdrt_camera_release(cam);
    kdrt_tree_release(tree);
    kdrt_scene_release(scene);
    return rc;
}
