/* shade.c - Whitted ray tracing with the Phong reflection model (the formulas are documented in
 * kdrt.h, "Rendering"): lights, shadows, mirror reflection, Snell refraction. */
#include "render/render.h"

#include <stdlib.h>
#include <string.h>

/* Shadow rays stop this fraction short of the light sample, so a sample on an emissive triangle
 * is not occluded by that triangle itself. */
#define KDRT__SHADOW_TFAR (1.0f - 1e-4f)

/* max without fmaxf's NaN rules, which keep GCC from inlining it (inputs here are finite). */
static inline float maxf(float a, float b) { return a > b ? a : b; }

static const float *vertex(const kdrt_scene *s, uint32_t tri, int k)
{
    return s->positions + 3 * (size_t)s->tri_vertex[3 * (size_t)tri + (size_t)k];
}

static float tri_area_normal(const kdrt_scene *s, uint32_t tri, float n[3])
{
    float e1[3], e2[3];
    kdrt__v3_sub(e1, vertex(s, tri, 1), vertex(s, tri, 0));
    kdrt__v3_sub(e2, vertex(s, tri, 2), vertex(s, tri, 0));
    kdrt__v3_cross(n, e1, e2);
    return 0.5f * kdrt__v3_normalize(n);
}

static const kdrt_material *tri_material(const kdrt__render_ctx *ctx, uint32_t tri)
{
    const kdrt_scene *s = ctx->scene;
    uint32_t m = s->tri_material ? s->tri_material[tri] : KDRT_INVALID_ID;
    return m < s->material_count ? &s->materials[m] : &ctx->default_material;
}

static bool emissive(const kdrt_material *m)
{
    return m->emission[0] > 0.0f || m->emission[1] > 0.0f || m->emission[2] > 0.0f;
}

/* Build the emitter of material `mat` (KDRT_INVALID_ID: every emissive material). Returns
 * false on OOM; an emitter with count 0 is simply unused. */
static bool emitter_build(const kdrt__render_ctx *ctx, uint32_t mat, const float scale[3], kdrt__emitter *e)
{
    const kdrt_scene *s = ctx->scene;
    memset(e, 0, sizeof *e);
    size_t n = 0;
    for (size_t t = 0; t < s->triangle_count; t++) {
        uint32_t tm = s->tri_material ? s->tri_material[t] : KDRT_INVALID_ID;
        if (tm == mat && tm < s->material_count) n++;
    }
    if (n == 0) return true;
    e->tris = kdrt__malloc_array(n, sizeof *e->tris);
    e->cdf = kdrt__malloc_array(n, sizeof *e->cdf);
    if (!e->tris || !e->cdf) return false;
    double sum = 0.0;
    uint32_t k = 0;
    double *acc = kdrt__malloc_array(n, sizeof *acc);
    if (!acc) return false;
    for (size_t t = 0; t < s->triangle_count; t++) {
        uint32_t tm = s->tri_material ? s->tri_material[t] : KDRT_INVALID_ID;
        if (tm != mat || tm >= s->material_count) continue;
        float nrm[3];
        float a = tri_area_normal(s, (uint32_t)t, nrm);
        if (!(a > 0.0f)) continue;   /* degenerate triangles emit nothing */
        sum += a;
        e->tris[k] = (uint32_t)t;
        acc[k] = sum;
        k++;
    }
    for (uint32_t i = 0; i < k; i++) e->cdf[i] = (float)(acc[i] / sum);
    if (k) e->cdf[k - 1] = 1.0f;
    free(acc);
    e->count = k;
    e->total_area = (float)sum;
    const kdrt_material *m = &s->materials[mat];
    for (int i = 0; i < 3; i++) e->emission[i] = m->emission[i] * scale[i];
    return true;
}

static void prepare_light(kdrt__light *pl, const kdrt_light *l)
{
    pl->light = *l;
    kdrt__v3_copy(pl->dir_unit, l->direction);
    if (!(kdrt__v3_normalize(pl->dir_unit) > 0.0f)) kdrt__v3_set(pl->dir_unit, 0.0f, -1.0f, 0.0f);
    pl->cos_cone = cosf(l->cone_angle);
}

/* Whether the scene has a KDRT_LIGHT_TRIANGLES light of material m. */
static bool emitter_light_of(const kdrt_scene *s, uint32_t m)
{
    for (size_t i = 0; i < s->light_count; i++)
        if (s->lights[i].type == KDRT_LIGHT_TRIANGLES && s->lights[i].material == m) return true;
    return false;
}

kdrt_status kdrt__render_ctx_init(kdrt__render_ctx *ctx)
{
    const kdrt_scene *s = ctx->scene;
    ctx->default_material = s->default_material;
    ctx->lights = NULL;
    ctx->emitters = NULL;
    ctx->light_count = ctx->emitter_count = 0;
    uint32_t n = ctx->opt.area_light_samples;
    uint32_t g = (uint32_t)lrint(sqrt((double)n));
    ctx->area_grid = g < 1 ? 1 : g;

    /* Every emissive material is an area light: through the scene's KDRT_LIGHT_TRIANGLES light
     * of it (with that light's colour and intensity), or else automatically (scale 1), next to
     * the point, spot and area lights. */
    size_t nl = s->light_count, ne = 0;
    for (size_t i = 0; i < nl; i++)
        if (s->lights[i].type == KDRT_LIGHT_TRIANGLES) ne++;
    for (size_t m = 0; m < s->material_count; m++)
        if (emissive(&s->materials[m]) && !emitter_light_of(s, (uint32_t)m)) ne++;
    ctx->lights = kdrt__calloc_array(nl ? nl : 1, sizeof *ctx->lights);
    ctx->emitters = kdrt__calloc_array(ne ? ne : 1, sizeof *ctx->emitters);
    if (!ctx->lights || !ctx->emitters) goto oom;

    for (size_t i = 0; i < nl; i++) {
        const kdrt_light *l = &s->lights[i];
        if (l->type == KDRT_LIGHT_TRIANGLES) {
            float scale[3];
            for (int c = 0; c < 3; c++) scale[c] = l->color[c] * l->intensity;
            if (!emitter_build(ctx, l->material, scale, &ctx->emitters[ctx->emitter_count++])) goto oom;
        } else {
            prepare_light(&ctx->lights[ctx->light_count++], l);
        }
    }
    const float one[3] = {1.0f, 1.0f, 1.0f};
    for (size_t m = 0; m < s->material_count; m++)
        if (emissive(&s->materials[m]) && !emitter_light_of(s, (uint32_t)m) &&
            !emitter_build(ctx, (uint32_t)m, one, &ctx->emitters[ctx->emitter_count++]))
            goto oom;
    bool any = ctx->light_count > 0;
    for (uint32_t i = 0; i < ctx->emitter_count; i++) any = any || ctx->emitters[i].count > 0;
    if (!any && nl == 0) {
        /* Headlight: at the eye, raised by a quarter of the viewing distance (kdrt.h). */
        kdrt_light l;
        kdrt_light_init(&l);
        const kdrt_camera *cam = &ctx->camera;
        float d[3];
        kdrt__v3_sub(d, cam->look_at, cam->eye);
        kdrt__v3_madd(l.position, cam->eye, 0.25f * kdrt__v3_len(d), cam->up_ortho);
        prepare_light(&ctx->lights[0], &l);
        ctx->light_count = 1;
    }
    /* Only area lights and emitters draw random numbers (area_light, emitter_sample). */
    ctx->random = ctx->emitter_count > 0;
    for (uint32_t i = 0; i < ctx->light_count; i++)
        ctx->random = ctx->random || ctx->lights[i].light.type == KDRT_LIGHT_AREA;
    return KDRT_OK;
oom:
    kdrt__render_ctx_free(ctx);
    return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory preparing the lights");
}

void kdrt__render_ctx_free(kdrt__render_ctx *ctx)
{
    if (ctx->emitters) {
        for (uint32_t i = 0; i < ctx->emitter_count; i++) {
            free(ctx->emitters[i].tris);
            free(ctx->emitters[i].cdf);
        }
    }
    free(ctx->emitters);
    free(ctx->lights);
    ctx->emitters = NULL;
    ctx->lights = NULL;
    ctx->emitter_count = ctx->light_count = 0;
}

/* What shading needs to know about a hit. */
typedef struct surface {
    float p[3];       /* hit point from the barycentrics (error bounded by the vertices, not t) */
    float ng[3];      /* unit geometric normal, on the side the ray came from */
    float n[3];       /* unit shading normal, same side */
    float v[3];       /* unit vector towards the ray origin */
    float eps;        /* offset for secondary ray origins */
    bool entering;    /* the ray hit the front (counter-clockwise) side */
    const kdrt_material *m;
} surface;

/* The media a path is inside, innermost first: each refraction into a front face pushes the
 * material, each refraction out of a back face pops it, so a ray leaving water into the glass
 * around it bends by n_water / n_glass, not n_water / 1. Entries live in the frames of the
 * secondary4 and secondary16 calls down the path; NULL is the outside (index 1). */
typedef struct medium {
    const kdrt_material *m;
    float ior;
    const struct medium *outer;
} medium;

#define MEDIA_COPIES 4   /* media above one that a ray leaves out of order, copied (secondary_lanes) */

static void surface_at(const kdrt__render_ctx *ctx, const float d[3], const kdrt_hit *hit, surface *sf)
{
    const kdrt_scene *s = ctx->scene;
    uint32_t t = hit->prim;
    const float *p0 = vertex(s, t, 0), *p1 = vertex(s, t, 1), *p2 = vertex(s, t, 2);
    float w = 1.0f - hit->u - hit->v, mag = 0.0f;
    for (int i = 0; i < 3; i++) {
        sf->p[i] = w * p0[i] + hit->u * p1[i] + hit->v * p2[i];
        mag = maxf(mag, maxf(fabsf(p0[i]), maxf(fabsf(p1[i]), fabsf(p2[i]))));
    }
    /* The interpolated point lies within a few ulps of the largest vertex coordinate of the true
     * plane; 2^-18 of that magnitude (32 ulps) clears it at any scale. */
    sf->eps = maxf(mag * 0x1p-18f, 0x1p-100f);

    float e1[3], e2[3], ng[3];
    kdrt__v3_sub(e1, p1, p0);
    kdrt__v3_sub(e2, p2, p0);
    kdrt__v3_cross(ng, e1, e2);
    kdrt__v3_normalize(ng);
    sf->entering = kdrt__v3_dot(d, ng) < 0.0f;
    float side = sf->entering ? 1.0f : -1.0f;
    kdrt__v3_scale(sf->ng, ng, side);
    kdrt__v3_scale(sf->v, d, -1.0f);

    kdrt__v3_copy(sf->n, sf->ng);
    if (s->tri_normal && s->normals) {
        const uint32_t *ni = s->tri_normal + 3 * (size_t)t;
        if (ni[0] < s->normal_count && ni[1] < s->normal_count && ni[2] < s->normal_count) {
            const float *n0 = s->normals + 3 * (size_t)ni[0], *n1 = s->normals + 3 * (size_t)ni[1],
                        *n2 = s->normals + 3 * (size_t)ni[2];
            float n[3];
            for (int i = 0; i < 3; i++) n[i] = w * n0[i] + hit->u * n1[i] + hit->v * n2[i];
            /* Orient the file's normal like the winding, then towards the ray; where it still
             * faces away from the viewer (silhouettes of coarse meshes) keep the geometric one. */
            if (kdrt__v3_normalize(n) > 0.0f && kdrt__v3_finite(n)) {
                if (kdrt__v3_dot(n, ng) < 0.0f) kdrt__v3_scale(n, n, -1.0f);
                kdrt__v3_scale(n, n, side);
                if (kdrt__v3_dot(n, sf->v) > 0.0f) kdrt__v3_copy(sf->n, n);
            }
        }
    }
    sf->m = tri_material(ctx, t);
}

static float clamp01(float x) { return x > 0.0f ? (x < 1.0f ? x : 1.0f) : 0.0f; }
static float max3(const float c[3]) { return maxf(c[0], maxf(c[1], c[2])); }

/* The shadow ray from the surface point (origin offset towards the lit side) to `target`. */
static void shadow_ray(const surface *sf, const float target[3], kdrt_ray *r)
{
    kdrt__v3_madd(r->org, sf->p, sf->eps, sf->ng);
    kdrt__v3_sub(r->dir, target, r->org);
    r->tnear = 0.0f;
    r->tfar = KDRT__SHADOW_TFAR;
}

/* Is `target` visible from the surface point? */
static bool visible(const kdrt__render_ctx *ctx, const surface *sf, const float target[3],
                    kdrt__counters *counters)
{
    if (!ctx->opt.shadows) return true;
    kdrt_ray r;
    shadow_ray(sf, target, &r);
    counters->shadow++;
    return !ctx->accel.occluded(ctx->accel.ctx, &r);
}

/* Phong diffuse + specular for light arriving along unit L with irradiance-like factor e. */
static void phong(const surface *sf, float opacity, const float l[3], const float e[3], float rgb[3])
{
    float ndl = kdrt__v3_dot(sf->n, l);
    if (ndl <= 0.0f) return;
    float r[3];
    kdrt__v3_scale(r, sf->n, 2.0f * ndl);
    kdrt__v3_sub(r, r, l);
    float rv = kdrt__v3_dot(r, sf->v);
    const kdrt_material *m = sf->m;
    float spec = 0.0f;
    if (rv > 0.0f && max3(m->specular) > 0.0f) spec = powf(rv, maxf(m->shininess, 0.0f));
    for (int i = 0; i < 3; i++)
        rgb[i] += e[i] * (opacity * m->diffuse[i] * ndl + m->specular[i] * spec);
}

/* Light from a point source at lp with intensity colour*scale and the light's fall-off, before
 * the shadow test: false when it cannot light the surface point; else the unit direction dl
 * towards it and the factor f. */
static bool point_light(const surface *sf, const kdrt__light *pl, const float lp[3], float scale,
                        float dl[3], float *f)
{
    const kdrt_light *l = &pl->light;
    kdrt__v3_sub(dl, lp, sf->p);
    float d = kdrt__v3_normalize(dl);
    if (!(d > 0.0f) || kdrt__v3_dot(dl, sf->ng) <= 0.0f || kdrt__v3_dot(dl, sf->n) <= 0.0f) return false;
    *f = scale / (l->attenuation[0] + l->attenuation[1] * d + l->attenuation[2] * d * d);
    if (l->type == KDRT_LIGHT_SPOT) {
        float c = -kdrt__v3_dot(dl, pl->dir_unit);
        if (c < pl->cos_cone || c <= 0.0f) return false;
        *f *= powf(c, l->spot_exponent);
    }
    return *f > 0.0f;
}

/* The lit point's Phong terms from a point-light sample that passed the shadow test. */
static void point_add(const surface *sf, float opacity, const kdrt__light *pl, const float dl[3],
                      float f, float rgb[3])
{
    float e[3];
    kdrt__v3_scale(e, pl->light.color, f);
    phong(sf, opacity, dl, e, rgb);
}

static void point_sample(const kdrt__render_ctx *ctx, const surface *sf, float opacity,
                         const kdrt__light *pl, const float lp[3], float scale, float rgb[3],
                         kdrt__counters *counters)
{
    float dl[3], f;
    if (!point_light(sf, pl, lp, scale, dl, &f)) return;
    if (!visible(ctx, sf, lp, counters)) return;
    point_add(sf, opacity, pl, dl, f, rgb);
}

static void emitter_sample(const kdrt__render_ctx *ctx, const surface *sf, float opacity,
                           const kdrt__emitter *em, float xi0, kdrt__rng *rng, float rgb[3],
                           kdrt__counters *counters)
{
    /* Binary search of the area CDF: the first entry >= xi0. */
    uint32_t lo = 0, hi = em->count - 1;
    while (lo < hi) {
        uint32_t mid = (lo + hi) / 2;
        if (em->cdf[mid] < xi0) lo = mid + 1;
        else hi = mid;
    }
    uint32_t tri = em->tris[lo];
    const kdrt_scene *s = ctx->scene;
    /* Uniform point on the triangle (Shirley's square-root warp). */
    float r1 = sqrtf(kdrt__rng_float(rng)), r2 = kdrt__rng_float(rng);
    float b0 = 1.0f - r1, b1 = r2 * r1, b2 = 1.0f - b0 - b1;
    const float *p0 = vertex(s, tri, 0), *p1 = vertex(s, tri, 1), *p2 = vertex(s, tri, 2);
    float lp[3], nl[3], dl[3];
    for (int i = 0; i < 3; i++) lp[i] = b0 * p0[i] + b1 * p1[i] + b2 * p2[i];
    tri_area_normal(s, tri, nl);
    kdrt__v3_sub(dl, lp, sf->p);
    float d2 = kdrt__v3_dot(dl, dl);
    float d = kdrt__v3_normalize(dl);
    if (!(d > 0.0f) || kdrt__v3_dot(dl, sf->ng) <= 0.0f || kdrt__v3_dot(dl, sf->n) <= 0.0f) return;
    float cl = fabsf(kdrt__v3_dot(dl, nl));
    float n = (float)(ctx->area_grid * ctx->area_grid);
    float f = em->total_area * cl / (n * d2);
    if (!(f > 0.0f)) return;
    if (!visible(ctx, sf, lp, counters)) return;
    float e[3];
    kdrt__v3_scale(e, em->emission, f);
    phong(sf, opacity, dl, e, rgb);
}

/* Stratified jittered samples over an area light's parallelogram: one per cell of a g x g grid. */
static void area_light(const kdrt__render_ctx *ctx, const surface *sf, float opacity, const kdrt__light *pl,
                       kdrt__rng *rng, float rgb[3], kdrt__counters *counters)
{
    const kdrt_light *l = &pl->light;
    uint32_t g = ctx->area_grid;
    float scale = l->intensity / (float)(g * g);
    for (uint32_t a = 0; a < g; a++)
        for (uint32_t b = 0; b < g; b++) {
            float su = ((float)a + kdrt__rng_float(rng)) / (float)g;
            float sv = ((float)b + kdrt__rng_float(rng)) / (float)g;
            float lp[3];
            for (int k = 0; k < 3; k++) lp[k] = l->position[k] + su * l->edge_u[k] + sv * l->edge_v[k];
            point_sample(ctx, sf, opacity, pl, lp, scale, rgb, counters);
        }
}

static void emitters_light(const kdrt__render_ctx *ctx, const surface *sf, float opacity, kdrt__rng *rng,
                           float rgb[3], kdrt__counters *counters)
{
    uint32_t g = ctx->area_grid;
    for (uint32_t i = 0; i < ctx->emitter_count; i++) {
        const kdrt__emitter *em = &ctx->emitters[i];
        if (!em->count) continue;
        uint32_t n = g * g;
        for (uint32_t k = 0; k < n; k++) {
            float xi0 = ((float)k + kdrt__rng_float(rng)) / (float)n;   /* stratified over area */
            emitter_sample(ctx, sf, opacity, em, xi0, rng, rgb, counters);
        }
    }
}

static void direct_light(const kdrt__render_ctx *ctx, const surface *sf, float opacity, kdrt__rng *rng,
                         float rgb[3], kdrt__counters *counters)
{
    for (uint32_t i = 0; i < ctx->light_count; i++) {
        const kdrt__light *pl = &ctx->lights[i];
        if (pl->light.type == KDRT_LIGHT_AREA) area_light(ctx, sf, opacity, pl, rng, rgb, counters);
        else point_sample(ctx, sf, opacity, pl, pl->light.position, pl->light.intensity, rgb, counters);
    }
    emitters_light(ctx, sf, opacity, rng, rgb, counters);
}

/* A secondary ray from the surface point along dir, its origin offset to the side (+1: the
 * geometric normal's, -1: the other). */
static void secondary_ray(const surface *sf, const float dir[3], float side, kdrt_ray *r)
{
    kdrt__v3_madd(r->org, sf->p, side * sf->eps, sf->ng);
    kdrt__v3_copy(r->dir, dir);
    r->tnear = 0.0f;
    r->tfar = INFINITY;
}

static void mirror(const float d[3], const float n[3], float r[3])
{
    kdrt__v3_madd(r, d, -2.0f * kdrt__v3_dot(d, n), n);   /* R = D - 2(D.N)N */
    kdrt__v3_normalize(r);
}

/* Snell's law: refract unit d through unit n (facing the ray) with eta = n1/n2. Returns false
 * on total internal reflection (sin^2 of the transmitted angle > 1). */
static bool refract(const float d[3], const float n[3], float eta, float t[3])
{
    float cosi = -kdrt__v3_dot(d, n);
    float sin2t = eta * eta * (1.0f - cosi * cosi);
    if (sin2t > 1.0f) return false;
    float cost = sqrtf(1.0f - sin2t);
    for (int i = 0; i < 3; i++) t[i] = eta * d[i] + (eta * cosi - cost) * n[i];
    kdrt__v3_normalize(t);
    return true;
}

/* A hit being shaded: its surface and the material's split into opacity and transparency. */
typedef struct shading {
    surface sf;
    float d[3];          /* unit ray direction */
    float opacity, transparency, reflectivity;
    bool lit;            /* direct light is to be added */
} shading;

/* Start shading a hit of a ray with direction dir: rgb gets the emission and ambient terms.
 * Returns false when the colour is already final (a material without lighting, illum 0). */
static bool shade_begin(const kdrt__render_ctx *ctx, const float dir[3], const kdrt_hit *hit, shading *sh,
                        float rgb[3])
{
    kdrt__v3_copy(sh->d, dir);
    kdrt__v3_normalize(sh->d);
    surface_at(ctx, sh->d, hit, &sh->sf);
    const kdrt_material *m = sh->sf.m;
    if (m->illum == 0) {
        kdrt__v3_copy(rgb, m->diffuse);
        return false;
    }
    sh->transparency = clamp01(m->transparency);
    sh->reflectivity = clamp01(m->reflectivity);
    sh->opacity = 1.0f - sh->transparency;
    bool ka_zero = m->ambient[0] == 0.0f && m->ambient[1] == 0.0f && m->ambient[2] == 0.0f;
    const float *ka = ka_zero ? m->diffuse : m->ambient;
    for (int i = 0; i < 3; i++) rgb[i] = m->emission[i] + sh->opacity * ka[i] * ctx->opt.ambient[i];
    /* A surface with neither diffuse nor specular response (clear glass, a perfect mirror)
     * needs no light samples and so no shadow rays. */
    sh->lit = sh->opacity * max3(m->diffuse) > 0.0f || max3(m->specular) > 0.0f;
    return true;
}

static void secondary4(const kdrt__render_ctx *ctx, const shading *sh, int shaded, uint32_t depth,
                       const float *weight, kdrt__rng *const *rng, const medium *const *med, float *rgb,
                       kdrt__counters *counters);

static void trace(const kdrt__render_ctx *ctx, const kdrt_ray *ray, uint32_t depth, float weight,
                  kdrt__rng *rng, const medium *med, float rgb[3], kdrt__counters *counters)
{
    kdrt_hit hit;
    if (!ctx->accel.intersect(ctx->accel.ctx, ray, &hit)) {
        kdrt__v3_copy(rgb, ctx->opt.background);
        return;
    }
    shading sh;
    if (!shade_begin(ctx, ray->dir, &hit, &sh, rgb)) return;
    if (sh.lit) direct_light(ctx, &sh.sf, sh.opacity, rng, rgb, counters);
    secondary4(ctx, &sh, 1, depth, &weight, &rng, &med, rgb, counters);   /* lane 0 only */
}

/* The sampling state of the camera sample at image point (x, y): a hash of the seed and the
 * position, so a sample's value does not depend on which thread or tile traces it. */
static kdrt__rng camera_rng(const kdrt__render_ctx *ctx, float x, float y)
{
    uint32_t bx, by;
    memcpy(&bx, &x, 4);
    memcpy(&by, &y, 4);
    kdrt__rng rng = {kdrt__mix64(ctx->opt.seed ^ kdrt__mix64(((uint64_t)bx << 32) | by))};
    return rng;
}

void kdrt__trace_camera(const kdrt__render_ctx *ctx, float x, float y, float rgb[3],
                        kdrt__counters *counters)
{
    kdrt_ray ray;
    kdrt__camera_ray(&ctx->camera, x, y, &ray);
    kdrt__rng rng = camera_rng(ctx, x, y);
    trace(ctx, &ray, 0, 1.0f, &rng, NULL, rgb, counters);
}

/* trace_lanes for four and for sixteen lanes (below). */
static void trace4(const kdrt__render_ctx *ctx, const kdrt_ray *rays, int lanes, uint32_t depth,
                   const float *weight, kdrt__rng *const *rng, const medium *const *med, float *rgb,
                   kdrt__counters *counters);
static void trace16(const kdrt__render_ctx *ctx, const kdrt_ray *rays, int lanes, uint32_t depth,
                    const float *weight, kdrt__rng *const *rng, const medium *const *med, float *rgb,
                    kdrt__counters *counters);

/* The medium a ray refracted at a surface of m travels in, from the current one cur, and eta =
 * n1 / n2 there: entering m goes from cur into m (pushed as *inner); leaving m goes into the
 * medium around it when m is the innermost, into cur when the path never entered m (a camera
 * inside it), and, when m lies under media entered after it (overlapping objects), nowhere: the
 * ray stays in the innermost medium (eta 1) and m leaves the stack (the media above it copied
 * into popped, onto m's outer; with more than MEDIA_COPIES above it, m stays, a rare case). */
static const medium *refracted_medium(const medium *cur, const kdrt_material *m, bool entering, medium *inner,
                                      medium popped[MEDIA_COPIES], float *eta)
{
    float ior = m->ior > 0.0f ? m->ior : 1.0f;
    if (entering) {
        inner->m = m;
        inner->ior = ior;
        inner->outer = cur;
        *eta = (cur ? cur->ior : 1.0f) / ior;
        return inner;
    }
    int above = 0;
    const medium *p = cur;
    for (; p && p->m != m; p = p->outer) above++;
    if (!p) {
        *eta = ior / (cur ? cur->ior : 1.0f);
        return cur;
    }
    if (p == cur) {
        *eta = ior / (cur->outer ? cur->outer->ior : 1.0f);
        return cur->outer;
    }
    *eta = 1.0f;
    if (above > MEDIA_COPIES) return cur;
    const medium *q = cur;
    for (int k = 0; k < above; k++, q = q->outer) {
        popped[k] = *q;
        popped[k].outer = k + 1 < above ? &popped[k + 1] : p->outer;
    }
    return &popped[0];
}

/* The rays of the lanes of `go` (n = 4 or 16 lanes) traced by trace_lanes: as a packet of four
 * when they all lie in one group of four lanes, else of n. */
static inline __attribute__((always_inline)) void trace_go(const kdrt__render_ctx *ctx, const int n,
                                                           const kdrt_ray *r, int go, uint32_t depth,
                                                           const float *w, kdrt__rng *const *rng,
                                                           const medium *const *med, float *rgb,
                                                           kdrt__counters *counters)
{
    for (int g = 0; g < n; g += 4)
        if (!(go & ~(15 << g))) {
            trace4(ctx, r + g, go >> g, depth, w + g, rng + g, med + g, rgb + 3 * g, counters);
            return;
        }
    trace16(ctx, r, go, depth, w, rng, med, rgb, counters);
}

/* After the direct light: the refracted and the reflected rays of the shaded lanes of a packet
 * of n = 4 or 16 (sh, weight, rng and rgb indexed by lane; only the lanes of `shaded` are read).
 * Refraction first, then reflection, each kind traced as one packet (trace_go: of four when the
 * rays lie in one group of four lanes, else of sixteen), and each lane's colour updated in that
 * order: a lane gets what it gets alone (trace() calls secondary4 for its one lane). Packets of
 * sixteen for a sixteen-ray packet's secondary rays, instead of four packets of four: callgrind,
 * bench_render bunny (mirror floor), kdrt_render(): 1.2 % fewer instructions and 10.5 % fewer
 * mispredicted branches; the same colours (test_render's packets_match_single).
 *
 * Per lane, in arrays of the caller's (SECONDARY below): the rays and their weights, their colours
 * (tmp, 3 per lane), the share of total internal reflection (zeroed), the reflected rays' colour
 * mix, the media entered by this bounce's refracted rays (inner), stacks with a medium taken from
 * under others (popped), and the medium each traced ray travels in (rmed). */

static inline __attribute__((always_inline)) void secondary_lanes(
    const kdrt__render_ctx *ctx, const int n, const shading *sh, int shaded, uint32_t depth,
    const float *weight, kdrt__rng *const *rng, const medium *const *med, float *rgb,
    kdrt__counters *counters, kdrt_ray *r, float *w, float *tmp, float *tir_weight, float (*mix)[3],
    medium *inner, medium (*popped)[MEDIA_COPIES], const medium **rmed)
{
    int go = 0;
    for (int i = 0; i < n; i++) {
        if (!((shaded >> i) & 1)) continue;
        const surface *sf = &sh[i].sf;
        const kdrt_material *m = sf->m;
        float transparency = sh[i].transparency;
        if (!(transparency > 0.0f)) continue;
        w[i] = weight[i] * transparency * max3(m->transmission_filter);
        if (!(w[i] >= ctx->opt.min_contribution)) continue;
        float eta, t[3];
        rmed[i] = refracted_medium(med[i], m, sf->entering, &inner[i], popped[i], &eta);
        bool ok = refract(sh[i].d, sf->n, eta, t);
        if (ok && kdrt__v3_dot(t, sf->ng) >= 0.0f) ok = refract(sh[i].d, sf->ng, eta, t);
        if (!ok) {
            tir_weight[i] = transparency;
            continue;
        }
        counters->refraction++;
        secondary_ray(sf, t, -1.0f, &r[i]);
        go |= 1 << i;
    }
    if (go) {
        trace_go(ctx, n, r, go, depth + 1, w, rng, rmed, tmp, counters);
        for (int i = 0; i < n; i++)
            if ((go >> i) & 1) {
                const kdrt_material *m = sh[i].sf.m;
                for (int k = 0; k < 3; k++) rgb[3 * i + k] += sh[i].transparency * m->transmission_filter[k] * tmp[3 * i + k];
            }
    }
    go = 0;
    for (int i = 0; i < n; i++) {
        if (!((shaded >> i) & 1)) continue;
        const surface *sf = &sh[i].sf;
        const kdrt_material *m = sf->m;
        float spec_max = max3(m->specular);
        float tint[3];
        for (int k = 0; k < 3; k++) tint[k] = spec_max > 0.0f ? maxf(m->specular[k], 0.0f) / spec_max : 1.0f;
        float kr = sh[i].reflectivity;
        if (!(kr > 0.0f || tir_weight[i] > 0.0f)) continue;
        w[i] = weight[i] * maxf(kr * max3(tint), tir_weight[i]);
        if (!(w[i] >= ctx->opt.min_contribution)) continue;
        float d[3];
        mirror(sh[i].d, sf->n, d);
        if (kdrt__v3_dot(d, sf->ng) <= 0.0f) mirror(sh[i].d, sf->ng, d);
        counters->reflection++;
        secondary_ray(sf, d, 1.0f, &r[i]);
        for (int k = 0; k < 3; k++) mix[i][k] = kr * tint[k] + tir_weight[i];
        go |= 1 << i;
    }
    if (go) {
        trace_go(ctx, n, r, go, depth + 1, w, rng, med, tmp, counters);   /* mirrors stay in the medium */
        for (int i = 0; i < n; i++)
            if ((go >> i) & 1)
                for (int k = 0; k < 3; k++) rgb[3 * i + k] += mix[i][k] * tmp[3 * i + k];
    }
}

/* secondary_lanes for N lanes, with its per-lane arrays sized N: secondary4's frame stays small
 * for trace()'s single rays (944 bytes against 3248 for secondary16). */
#define SECONDARY(name, N)                                                                          \
    static void name(const kdrt__render_ctx *ctx, const shading *sh, int shaded, uint32_t depth,    \
                     const float *weight, kdrt__rng *const *rng, const medium *const *med, float *rgb, \
                     kdrt__counters *counters)                                                      \
    {                                                                                               \
        if (!shaded || depth >= ctx->opt.max_depth) return;                                         \
        kdrt_ray r[N];                                                                              \
        float w[N], tmp[3 * (N)], tir_weight[N] = {0.0f}, mix[N][3];                                \
        medium inner[N], popped[N][MEDIA_COPIES];                                                   \
        const medium *rmed[N];                                                                      \
        secondary_lanes(ctx, N, sh, shaded, depth, weight, rng, med, rgb, counters, r, w, tmp,      \
                        tir_weight, mix, inner, popped, rmed);                                      \
    }
SECONDARY(secondary4, 4)
SECONDARY(secondary16, 16)

/* trace() for the rays of the lanes set in `lanes` (n = 4 or 16 lanes), into rgb + 3 i: the
 * closest hits as one packet, then each lane's shading as in trace(), light by light in the same
 * order, except that the shadow rays of a point or spot light go out as one packet for all lanes,
 * and the refracted and the reflected rays as packets too (secondary4 or secondary16). Each
 * lane computes the same values in the same order as trace() does alone (area lights and
 * emitters stay per lane, with the lane's own sampling state), so the colours are bit-identical.
 * A single ray takes trace() itself. */
static inline __attribute__((always_inline)) void trace_lanes(const kdrt__render_ctx *ctx, const int n,
                                                              const kdrt_ray *rays, int lanes, uint32_t depth,
                                                              const float *weight, kdrt__rng *const *rng,
                                                              const medium *const *med, float *rgb,
                                                              kdrt__counters *counters)
{
    if (!(lanes & (lanes - 1))) {
        const int i = __builtin_ctz((unsigned)lanes);
        trace(ctx, &rays[i], depth, weight[i], rng[i], med[i], rgb + 3 * i, counters);
        return;
    }
    kdrt_hit hits[16];
    int hit = n == 16 ? ctx->accel.intersect16(ctx->accel.ctx, rays, lanes, hits)
                      : ctx->accel.intersect4(ctx->accel.ctx, rays, lanes, hits);
    shading sh[16];
    int lit = 0, shaded = 0;
    for (int i = 0; i < n; i++) {
        if (!((lanes >> i) & 1)) continue;
        float *c = rgb + 3 * i;
        if (!((hit >> i) & 1)) {
            kdrt__v3_copy(c, ctx->opt.background);
        } else if (shade_begin(ctx, rays[i].dir, &hits[i], &sh[i], c)) {
            shaded |= 1 << i;
            lit |= sh[i].lit << i;
        }
    }
    for (uint32_t k = 0; lit && k < ctx->light_count; k++) {
        const kdrt__light *pl = &ctx->lights[k];
        if (pl->light.type == KDRT_LIGHT_AREA) {
            for (int i = 0; i < n; i++)
                if ((lit >> i) & 1) area_light(ctx, &sh[i].sf, sh[i].opacity, pl, rng[i], rgb + 3 * i, counters);
            continue;
        }
        float dl[16][3], f[16];
        kdrt_ray sr[16];
        int want = 0;
        for (int i = 0; i < n; i++)
            if ((lit >> i) & 1 && point_light(&sh[i].sf, pl, pl->light.position, pl->light.intensity, dl[i], &f[i])) {
                want |= 1 << i;
                shadow_ray(&sh[i].sf, pl->light.position, &sr[i]);
            }
        int blocked = 0;
        if (want && ctx->opt.shadows) {
            counters->shadow += kdrt__lane_count(want);
            blocked = n == 16 ? ctx->accel.occluded16(ctx->accel.ctx, sr, want)
                              : ctx->accel.occluded4(ctx->accel.ctx, sr, want);
        }
        for (int i = 0; i < n; i++)
            if ((want & ~blocked) >> i & 1) point_add(&sh[i].sf, sh[i].opacity, pl, dl[i], f[i], rgb + 3 * i);
    }
    for (int i = 0; i < n; i++)
        if ((lit >> i) & 1) emitters_light(ctx, &sh[i].sf, sh[i].opacity, rng[i], rgb + 3 * i, counters);
    if (n == 16) secondary16(ctx, sh, shaded, depth, weight, rng, med, rgb, counters);
    else secondary4(ctx, sh, shaded, depth, weight, rng, med, rgb, counters);
}

static void trace4(const kdrt__render_ctx *ctx, const kdrt_ray *rays, int lanes, uint32_t depth,
                   const float *weight, kdrt__rng *const *rng, const medium *const *med, float *rgb,
                   kdrt__counters *counters)
{
    trace_lanes(ctx, 4, rays, lanes, depth, weight, rng, med, rgb, counters);
}

static void trace16(const kdrt__render_ctx *ctx, const kdrt_ray *rays, int lanes, uint32_t depth,
                    const float *weight, kdrt__rng *const *rng, const medium *const *med, float *rgb,
                    kdrt__counters *counters)
{
    trace_lanes(ctx, 16, rays, lanes, depth, weight, rng, med, rgb, counters);
}

/* Camera rays through the n image points of the lanes set, traced by trace_lanes. */
static inline __attribute__((always_inline)) void trace_camera_lanes(const kdrt__render_ctx *ctx, const int n,
                                                                     const float *x, const float *y, int lanes,
                                                                     float *rgb, kdrt__counters *counters)
{
    kdrt_ray rays[16];
    kdrt__rng rng[16];
    kdrt__rng *rp[16];
    float weight[16];
    const medium *med[16];
    kdrt__camera_rays(&ctx->camera, n, x, y, lanes, rays);
    for (int i = 0; i < n; i++) {
        rp[i] = &rng[i];
        weight[i] = 1.0f;
        med[i] = NULL;   /* camera rays start outside every object */
        /* A scene that draws no random numbers needs no seeds: two 64-bit mixes per camera ray,
         * 28 instructions per pixel (callgrind, bunny one-shot). */
        if ((lanes >> i) & 1) rng[i] = ctx->random ? camera_rng(ctx, x[i], y[i]) : (kdrt__rng){0};
    }
    if (lanes) trace_lanes(ctx, n, rays, lanes, 0, weight, rp, med, rgb, counters);
}

void kdrt__trace_camera4(const kdrt__render_ctx *ctx, const float x[4], const float y[4], int lanes,
                         float *rgb, kdrt__counters *counters)
{
    trace_camera_lanes(ctx, 4, x, y, lanes, rgb, counters);
}

void kdrt__trace_camera16(const kdrt__render_ctx *ctx, const float x[16], const float y[16], int lanes,
                          float *rgb, kdrt__counters *counters)
{
    trace_camera_lanes(ctx, 16, x, y, lanes, rgb, counters);
}
