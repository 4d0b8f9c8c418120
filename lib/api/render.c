/* api/render.c - public rendering functions: option checks over lib/render. The renderer asks
 * the tree through the internal traversal (no per-ray argument checks on the hot path). */
#include "kdtree/traverse.h"
#include "render/render.h"

#include <math.h>
#include <string.h>

#define CHECK_ARG(cond, ...) \
    do { if (!(cond)) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, __VA_ARGS__); } while (0)

void kdrt_render_options_init(kdrt_render_options *o)
{
    if (!o) return;
    memset(o, 0, sizeof *o);
    o->max_depth = 5;
    o->min_contribution = 1.0f / 256.0f;
    for (int i = 0; i < 3; i++) o->ambient[i] = 0.1f;
    o->area_light_samples = 16;
    o->shadows = 1;
    o->aa_mode = KDRT_AA_OFF;
    o->aa_threshold = 0.1f;
    o->aa_max_depth = 2;
    o->aa_grid = 4;
    o->threads = 0;
    o->schedule = KDRT_SCHEDULE_DYNAMIC;
    o->chunk = 0;
    o->tile_size = 16;
    o->seed = 0;
    o->progress = NULL;
    o->progress_user = NULL;
}

kdrt_status kdrt__render_check_options(const char *fn, const kdrt_render_options *o)
{
    CHECK_ARG(o->max_depth <= 64, "%s: max_depth %u > 64", fn, o->max_depth);
    CHECK_ARG(isfinite(o->min_contribution) && o->min_contribution >= 0.0f,
              "%s: min_contribution must be finite and >= 0", fn);
    CHECK_ARG(kdrt__v3_finite(o->background) && kdrt__v3_finite(o->ambient),
              "%s: background and ambient must be finite", fn);
    CHECK_ARG(o->area_light_samples >= 1 && o->area_light_samples <= 4096,
              "%s: area_light_samples %u not in [1, 4096]", fn, o->area_light_samples);
    CHECK_ARG(o->aa_mode >= KDRT_AA_OFF && o->aa_mode <= KDRT_AA_UNIFORM, "%s: unknown aa_mode %d", fn,
              (int)o->aa_mode);
    CHECK_ARG(isfinite(o->aa_threshold) && o->aa_threshold >= 0.0f, "%s: aa_threshold must be >= 0", fn);
    CHECK_ARG(o->aa_max_depth <= 8, "%s: aa_max_depth %u > 8", fn, o->aa_max_depth);
    CHECK_ARG(o->aa_grid >= 1 && o->aa_grid <= 64, "%s: aa_grid %u not in [1, 64]", fn, o->aa_grid);
    CHECK_ARG(o->threads >= 0, "%s: threads %d < 0 (0 = all cores)", fn, (int)o->threads);
    CHECK_ARG(o->schedule >= KDRT_SCHEDULE_STATIC && o->schedule <= KDRT_SCHEDULE_GUIDED,
              "%s: unknown schedule %d", fn, (int)o->schedule);
    CHECK_ARG(o->chunk <= 1u << 20, "%s: chunk %u too large", fn, o->chunk);
    CHECK_ARG(o->tile_size >= 1 && o->tile_size <= 1024, "%s: tile_size %u not in [1, 1024]", fn,
              o->tile_size);
    CHECK_ARG(o->reserved == 0, "%s: reserved must be 0", fn);
    return KDRT_OK;
}

static bool tree_intersect(const void *ctx, const kdrt_ray *ray, kdrt_hit *hit)
{
    return kdrt__intersect((const kdrt_tree *)ctx, ray, hit) != 0;
}

static bool tree_occluded(const void *ctx, const kdrt_ray *ray)
{
    return kdrt__occluded((const kdrt_tree *)ctx, ray) != 0;
}

static int tree_intersect4(const void *ctx, const kdrt_ray *rays, int lanes, kdrt_hit *hits)
{
    return kdrt__intersect4((const kdrt_tree *)ctx, rays, lanes, hits);
}

static int tree_occluded4(const void *ctx, const kdrt_ray *rays, int lanes)
{
    return kdrt__occluded4((const kdrt_tree *)ctx, rays, lanes);
}

static int tree_intersect16(const void *ctx, const kdrt_ray *rays, int lanes, kdrt_hit *hits)
{
    return kdrt__intersect16((const kdrt_tree *)ctx, rays, lanes, hits);
}

static int tree_occluded16(const void *ctx, const kdrt_ray *rays, int lanes)
{
    return kdrt__occluded16((const kdrt_tree *)ctx, rays, lanes);
}

kdrt__accel kdrt__tree_accel(const kdrt_tree *tree)
{
    kdrt__accel a = {tree, tree_intersect, tree_occluded, tree_intersect4, tree_occluded4, tree_intersect16,
                     tree_occluded16};
    return a;
}

static kdrt_status render(const char *fn, const kdrt_tree *tree, const kdrt_camera *camera,
                          const kdrt_render_options *options, uint32_t x0, uint32_t y0, uint32_t w,
                          uint32_t h, float *rgb_out, kdrt_render_stats *stats)
{
    double t0 = kdrt__now();
    CHECK_ARG(tree && camera && rgb_out, "%s: %s is NULL", fn, !tree ? "tree" : !camera ? "camera" : "rgb_out");
    kdrt_render_options defaults;
    if (!options) {
        kdrt_render_options_init(&defaults);
        options = &defaults;
    }
    kdrt_status s = kdrt__render_check_options(fn, options);
    if (s != KDRT_OK) return s;
    CHECK_ARG(w > 0 && h > 0 && x0 < camera->width && y0 < camera->height && w <= camera->width - x0 &&
                  h <= camera->height - y0,
              "%s: tile %ux%u at (%u, %u) is empty or outside the %ux%u image", fn, w, h, x0, y0,
              camera->width, camera->height);

    kdrt__render_ctx ctx;
    memset(&ctx, 0, sizeof ctx);
    ctx.scene = tree->scene;
    ctx.accel = kdrt__tree_accel(tree);
    ctx.camera = *camera;
    ctx.opt = *options;
    s = kdrt__render_ctx_init(&ctx);
    if (s != KDRT_OK) return s;
    kdrt__counters c;
    s = kdrt__render_region(&ctx, x0, y0, w, h, rgb_out, &c);
    kdrt__render_ctx_free(&ctx);
    if (s == KDRT_ERR_CANCELLED) return kdrt__fail(s, "%s: cancelled by the progress callback", fn);
    if (s != KDRT_OK) return s;
    if (stats) {
        memset(stats, 0, sizeof *stats);
        stats->primary_rays = c.primary;
        stats->supersample_rays = c.supersample;
        stats->shadow_rays = c.shadow;
        stats->reflection_rays = c.reflection;
        stats->refraction_rays = c.refraction;
        stats->pixels_supersampled = c.pixels_supersampled;
        stats->seconds = kdrt__now() - t0;
        double rays = (double)(c.primary + c.supersample + c.shadow + c.reflection + c.refraction);
        stats->mrays_per_second = stats->seconds > 0.0 ? rays / stats->seconds * 1e-6 : 0.0;
    }
    kdrt__clear_error();
    return KDRT_OK;
}

kdrt_status kdrt_render(const kdrt_tree *tree, const kdrt_camera *camera,
                        const kdrt_render_options *options, float *rgb_out, kdrt_render_stats *stats)
{
    if (!camera) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_render: camera is NULL");
    return render("kdrt_render", tree, camera, options, 0, 0, camera->width, camera->height, rgb_out,
                  stats);
}

kdrt_status kdrt_render_tile(const kdrt_tree *tree, const kdrt_camera *camera,
                             const kdrt_render_options *options, uint32_t x0, uint32_t y0, uint32_t w,
                             uint32_t h, float *rgb_out, kdrt_render_stats *stats)
{
    return render("kdrt_render_tile", tree, camera, options, x0, y0, w, h, rgb_out, stats);
}
