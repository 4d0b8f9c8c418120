/* render.h - the internal renderer: ray-query hooks, shading context, samplers, frame loop. */
#ifndef KDRT_RENDER_H
#define KDRT_RENDER_H

#include "camera/camera.h"
#include "core/core.h"
#include "scene/scene.h"

/* The two questions the renderer asks of an acceleration structure (closest hit, any hit).
 * Behind function pointers so the unit tests can check the shading against a brute-force
 * intersector independently of the kD-tree; one indirect call per ray is noise next to a
 * traversal. intersect returns true on a hit and fills *hit. */
typedef struct kdrt__accel {
    const void *ctx;
    bool (*intersect)(const void *ctx, const kdrt_ray *ray, kdrt_hit *hit);
    bool (*occluded)(const void *ctx, const kdrt_ray *ray);
    /* Four rays at once, the lanes of the bit mask `lanes`: the results intersect / occluded
     * give each ray alone, bit for bit (kdrt__intersect4). Return the mask of lanes hit;
     * intersect4 fills hits[i] of every lane. */
    int (*intersect4)(const void *ctx, const kdrt_ray *rays, int lanes, kdrt_hit *hits);
    int (*occluded4)(const void *ctx, const kdrt_ray *rays, int lanes);
    /* The same for sixteen rays (a 16-bit mask; kdrt__intersect16). */
    int (*intersect16)(const void *ctx, const kdrt_ray *rays, int lanes, kdrt_hit *hits);
    int (*occluded16)(const void *ctx, const kdrt_ray *rays, int lanes);
} kdrt__accel;

/* The lane order of a packet of sixteen over a 4 x 4 block of grid points: its four 2 x 2
 * sub-blocks in turn (lanes 4 b .. 4 b + 3 sub-block b), so that each group of four lanes is a
 * compact 2 x 2 block. Lane k is at column di, row dj of the block. */
static inline void kdrt__block16_lane(uint32_t k, uint32_t *di, uint32_t *dj)
{
    uint32_t b = k >> 2;
    *di = 2 * (b & 1u) + (k & 1u);
    *dj = 2 * (b >> 1) + ((k >> 1) & 1u);
}

/* Lanes set in a packet mask of up to 16 bits (__builtin_popcount is a libgcc call without
 * -mpopcnt). */
static inline uint32_t kdrt__lane_count(int m)
{
    uint32_t x = (uint32_t)m & 0xffffu;
    x = x - ((x >> 1) & 0x5555u);
    x = (x & 0x3333u) + ((x >> 2) & 0x3333u);
    x = (x + (x >> 4)) & 0x0f0fu;
    return (x + (x >> 8)) & 0x1fu;
}

/* The queries of a kD-tree (lib/api/render.c). */
struct kdrt_tree;
kdrt__accel kdrt__tree_accel(const struct kdrt_tree *tree);

/* Ray counters, one set per thread, summed at the end (integer sums: order independent). */
typedef struct kdrt__counters {
    uint64_t primary, supersample, shadow, reflection, refraction, pixels_supersampled;
} kdrt__counters;

/* One light sample source, prepared once per render. */
typedef struct kdrt__light {
    kdrt_light light;
    float dir_unit[3];     /* spot: normalised axis */
    float cos_cone;        /* spot: cos(cone_angle) */
} kdrt__light;

/* The emissive triangles of one material used as an area light: a CDF over their areas. */
typedef struct kdrt__emitter {
    uint32_t count;
    uint32_t *tris;        /* scene triangle indices */
    float *cdf;            /* count entries, increasing, cdf[count-1] == 1 */
    float total_area;
    float emission[3];     /* the material's emission times the light's colour and intensity */
} kdrt__emitter;

typedef struct kdrt__render_ctx {
    const kdrt_scene *scene;
    kdrt__accel accel;
    kdrt_camera camera;              /* a copy: renders never see later camera changes */
    kdrt_render_options opt;
    kdrt_material default_material;

    uint32_t light_count;
    kdrt__light *lights;
    uint32_t emitter_count;
    kdrt__emitter *emitters;
    uint32_t area_grid;              /* s of the s x s area-light samples */
    bool random;                     /* some light draws random numbers (an area light, an emitter) */
} kdrt__render_ctx;

/* Set up lights and emitters; ctx->scene, accel, camera and opt must be filled. */
kdrt_status kdrt__render_ctx_init(kdrt__render_ctx *ctx);
void kdrt__render_ctx_free(kdrt__render_ctx *ctx);

/* A small counter-based generator: the state is derived from what is being sampled (seed, image
 * position, path depth), never from a running sequence, so results are tile independent. */
typedef struct kdrt__rng {
    uint64_t state;
} kdrt__rng;

static inline uint64_t kdrt__mix64(uint64_t z)
{
    /* SplitMix64's finaliser (Steele, Lea & Flood 2014). */
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}
static inline float kdrt__rng_float(kdrt__rng *r)
{
    r->state += 0x9e3779b97f4a7c15ull;
    return (float)(kdrt__mix64(r->state) >> 40) * (1.0f / 16777216.0f); /* [0, 1) */
}

/* Colour of the ray from image point (x, y): traces the primary ray and everything after it. */
void kdrt__trace_camera(const kdrt__render_ctx *ctx, float x, float y, float rgb[3],
                        kdrt__counters *counters);

/* kdrt__trace_camera for the image points (x[i], y[i]) of the lanes i set in `lanes` (a 4-bit
 * mask), into rgb + 3 i: the same colours bit for bit, with the primary rays, the shadow rays of
 * point and spot lights and the reflected and refracted rays traced as packets of four. Best for
 * nearby points. */
void kdrt__trace_camera4(const kdrt__render_ctx *ctx, const float x[4], const float y[4], int lanes,
                         float *rgb, kdrt__counters *counters);
/* The same for sixteen points (a 16-bit mask), walked through the tree as one packet: best for a
 * 4 x 4 block given as four 2 x 2 blocks, lanes 4 g .. 4 g + 3 one 2 x 2 block. */
void kdrt__trace_camera16(const kdrt__render_ctx *ctx, const float x[16], const float y[16], int lanes,
                          float *rgb, kdrt__counters *counters);

/* Colour of pixel (px, py) for the configured AA mode, except adaptive, which needs the corner
 * grid (kdrt__render_region handles it). */
void kdrt__sample_pixel(const kdrt__render_ctx *ctx, uint32_t px, uint32_t py, float rgb[3],
                        kdrt__counters *counters);

/* Adaptive supersampling of pixel (px, py) from its 4 corner colours (c00 top-left, c10
 * top-right, c01 bottom-left, c11 bottom-right). */
/* kdrt__sample_pixel for the pixels (px[i], py[i]) of the lanes set in `lanes`, into rgb + 3 i,
 * with packets of four rays (kdrt__trace_camera4): the same colours and counts. */
void kdrt__sample_pixels4(const kdrt__render_ctx *ctx, const uint32_t px[4], const uint32_t py[4], int lanes,
                          float *rgb, kdrt__counters *counters);

void kdrt__sample_adaptive(const kdrt__render_ctx *ctx, uint32_t px, uint32_t py, const float c00[3],
                           const float c10[3], const float c01[3], const float c11[3], float rgb[3],
                           kdrt__counters *counters);

/* Render [x0, x0+w) x [y0, y0+h) into out (w*h*3 floats), tiles in parallel with OpenMP,
 * reporting to ctx->opt.progress if set: KDRT_ERR_CANCELLED (no message set) when it asked to
 * stop. */
kdrt_status kdrt__render_region(const kdrt__render_ctx *ctx, uint32_t x0, uint32_t y0, uint32_t w,
                                uint32_t h, float *out, kdrt__counters *counters);

/* Argument checks of kdrt_render_options shared by kdrt_render*() and kdrt_job_*() (api/render.c):
 * KDRT_OK, or KDRT_ERR_INVALID_ARGUMENT with "fn: what" in kdrt_last_error(). */
kdrt_status kdrt__render_check_options(const char *fn, const kdrt_render_options *o);

#endif
