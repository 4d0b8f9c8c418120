/* test_render.c - the Whitted renderer against closed-form expectations, determinism, tiles,
 * adaptive supersampling, reference images, image files. All renders go through the real
 * kD-tree (kdrt_tree_build) and the public kdrt_render(). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include <math.h>
#include <pthread.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kdrt.h"
#include "camera/camera.h"
#include "render/render.h"
#include "testutil.h"

/* ---------------------------------------------------------------------------------------- */
/* Scene helpers                                                                             */

static kdrt_scene *new_scene(void)
{
    kdrt_scene *s = NULL;
    assert_int_equal(kdrt_scene_create(&s), KDRT_OK);
    return s;
}

/* Quad a b c d (counter-clockwise seen from the front) as two triangles. */
static void add_quad(kdrt_scene *s, const float a[3], const float b[3], const float c[3],
                     const float d[3], uint32_t material)
{
    float pos[12];
    memcpy(pos, a, 12);
    memcpy(pos + 3, b, 12);
    memcpy(pos + 6, c, 12);
    memcpy(pos + 9, d, 12);
    const uint32_t idx[6] = {0, 1, 2, 0, 2, 3};
    assert_int_equal(kdrt_scene_add_mesh(s, pos, 4, idx, 2, NULL, NULL, material, NULL), KDRT_OK);
}

/* Axis-aligned rectangle on plane coordinate `axis` = v, spanning [lo0, hi0] x [lo1, hi1] on the
 * other two axes (in cyclic order axis+1, axis+2), facing +axis (facing < 0: -axis). */
static void add_rect(kdrt_scene *s, int axis, float v, float lo0, float hi0, float lo1, float hi1,
                     int facing, uint32_t material)
{
    int a1 = (axis + 1) % 3, a2 = (axis + 2) % 3;
    float p[4][3];
    const float c0[4] = {lo0, hi0, hi0, lo0}, c1[4] = {lo1, lo1, hi1, hi1};
    for (int i = 0; i < 4; i++) {
        p[i][axis] = v;
        p[i][a1] = c0[i];
        p[i][a2] = c1[i];
    }
    /* (a1, a2, axis) is right-handed, so this order faces +axis. */
    if (facing >= 0) add_quad(s, p[0], p[1], p[2], p[3], material);
    else add_quad(s, p[0], p[3], p[2], p[1], material);
}

static uint32_t add_material(kdrt_scene *s, const kdrt_material *m)
{
    uint32_t i;
    assert_int_equal(kdrt_scene_add_material(s, m, NULL, &i), KDRT_OK);
    return i;
}

static uint32_t flat_material(kdrt_scene *s, float r, float g, float b)
{
    kdrt_material m;
    kdrt_material_init(&m);
    m.illum = 0;   /* unlit: the colour is Kd exactly */
    m.diffuse[0] = r;
    m.diffuse[1] = g;
    m.diffuse[2] = b;
    return add_material(s, &m);
}

static kdrt_tree *build(kdrt_scene *s)
{
    kdrt_tree *t = NULL;
    assert_int_equal(kdrt_tree_build(s, NULL, &t), KDRT_OK);
    kdrt_scene_release(s);
    return t;
}

static kdrt_camera *camera(float ex, float ey, float ez, float ax, float ay, float az, float fov,
                           uint32_t w, uint32_t h)
{
    const float e[3] = {ex, ey, ez}, a[3] = {ax, ay, az}, u[3] = {0, 1, 0};
    kdrt_camera *c = NULL;
    assert_int_equal(kdrt_camera_create(e, a, u, fov, w, h, &c), KDRT_OK);
    return c;
}

static float *render(const kdrt_tree *t, const kdrt_camera *c, const kdrt_render_options *o,
                     kdrt_render_stats *st)
{
    uint32_t w, h;
    kdrt_camera_get_lens(c, NULL, &w, &h);
    float *img = malloc((size_t)w * h * 3 * sizeof(float));
    assert_non_null(img);
    assert_int_equal(kdrt_render(t, c, o, img, st), KDRT_OK);
    return img;
}

static bool near(double got, double want, double tol)
{
    return fabs(got - want) <= tol * (1.0 + fabs(want));
}

/* The primary ray of pixel (i, j) in double precision. */
static void pixel_ray(const kdrt_camera *c, uint32_t i, uint32_t j, double o[3], double d[3])
{
    kdrt_ray r;
    assert_int_equal(kdrt_camera_ray(c, (float)i + 0.5f, (float)j + 0.5f, &r), KDRT_OK);
    for (int k = 0; k < 3; k++) {
        o[k] = r.org[k];
        d[k] = r.dir[k];
    }
}

static double dot3(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
static void normalize3(double a[3])
{
    double l = sqrt(dot3(a, a));
    for (int k = 0; k < 3; k++) a[k] /= l;
}

/* ---------------------------------------------------------------------------------------- */
/* Phong on a plane                                                                          */

static const float KD[3] = {0.6f, 0.5f, 0.4f}, KS[3] = {0.3f, 0.3f, 0.3f};
static const float LCOL[3] = {1.0f, 0.9f, 0.8f};

/* Expected colour on the plane y = 0 at p seen from o, light at lp, per kdrt.h. */
static void phong_expect(const double p[3], const double o[3], const float lp[3], const float att[3],
                         float intensity, float shininess, const float ambient[3], bool lit, double out[3])
{
    double l[3] = {lp[0] - p[0], lp[1] - p[1], lp[2] - p[2]}, v[3] = {o[0] - p[0], o[1] - p[1], o[2] - p[2]};
    double dl = sqrt(dot3(l, l));
    normalize3(l);
    normalize3(v);
    double ndl = l[1];   /* N = +y */
    double r[3] = {-l[0], 2 * ndl - l[1], -l[2]};
    double rv = fmax(0.0, dot3(r, v));
    double f = intensity / (att[0] + att[1] * dl + att[2] * dl * dl);
    for (int k = 0; k < 3; k++) {
        out[k] = KD[k] * ambient[k];
        if (lit && ndl > 0) out[k] += LCOL[k] * f * (KD[k] * ndl + KS[k] * pow(rv, shininess));
    }
}

/* A point light of colour LCOL at lp. */
static kdrt_light plane_light(const float lp[3], const float att[3], float intensity)
{
    kdrt_light l;
    kdrt_light_init(&l);
    memcpy(l.position, lp, 12);
    memcpy(l.color, LCOL, 12);
    l.intensity = intensity;
    memcpy(l.attenuation, att, 12);
    return l;
}

/* The plane y = 0 (material KD, KS, shininess) under light l; with_material false: its
 * triangles have no material (the scene's default material shades them). */
static kdrt_scene *plane_scene_lit(const kdrt_light *l, float shininess, bool with_material)
{
    kdrt_scene *s = new_scene();
    kdrt_material m;
    kdrt_material_init(&m);
    memcpy(m.diffuse, KD, sizeof KD);
    memcpy(m.specular, KS, sizeof KS);
    m.shininess = shininess;
    uint32_t mat = with_material ? add_material(s, &m) : KDRT_INVALID_ID;
    add_rect(s, 1, 0.0f, -100, 100, -100, 100, 1, mat);
    assert_int_equal(kdrt_scene_add_light(s, l, NULL), KDRT_OK);
    return s;
}

/* The plane y = 0 under one point light. */
static kdrt_scene *plane_scene_of(const float lp[3], const float att[3], float intensity, float shininess,
                                  bool with_material)
{
    kdrt_light l = plane_light(lp, att, intensity);
    return plane_scene_lit(&l, shininess, with_material);
}

static kdrt_scene *plane_scene(const float lp[3], const float att[3], float intensity, float shininess)
{
    return plane_scene_of(lp, att, intensity, shininess, true);
}

/* Every pixel of a w x h render of the plane scene through c matches the Phong formula. */
static void check_phong_image(const float *img, const kdrt_camera *c, uint32_t w, uint32_t h,
                              const float lp[3], const float att[3], float intensity,
                              float shininess, const float ambient[3])
{
    for (uint32_t j = 0; j < h; j++)
        for (uint32_t i = 0; i < w; i++) {
            double o3[3], d[3], p[3], want[3];
            pixel_ray(c, i, j, o3, d);
            double tt = -o3[1] / d[1];
            for (int k = 0; k < 3; k++) p[k] = o3[k] + tt * d[k];
            phong_expect(p, o3, lp, att, intensity, shininess, ambient, true, want);
            const float *got = img + 3 * (j * w + i);
            for (int k = 0; k < 3; k++)
                if (!near(got[k], want[k], 2e-4))
                    fail_msg("attenuation (%g, %g, %g) pixel (%u,%u) ch %d: got %.6f want %.6f",
                             (double)att[0], (double)att[1], (double)att[2], i, j, k,
                             (double)got[k], want[k]);
        }
}

static void test_phong_plane(void **state)
{
    (void)state;
    const float lp[3] = {0.3f, 2.0f, -0.2f};
    const float atts[4][3] = {{1, 0, 0}, {0.5f, 0.3f, 0}, {0.2f, 0, 0.4f}, {0, 1, 0}};
    for (int a = 0; a < 4; a++) {
        kdrt_tree *t = build(plane_scene(lp, atts[a], 2.0f, 20.0f));
        kdrt_camera *c = camera(0, 3, 3, 0, 0, 0, 60, 48, 36);
        kdrt_render_options o;
        kdrt_render_options_init(&o);
        o.max_depth = 0;
        kdrt_render_stats st;
        float *img = render(t, c, &o, &st);
        assert_int_equal(st.primary_rays, 48 * 36);
        assert_int_equal(st.shadow_rays, 48 * 36);   /* the light is above every point */
        check_phong_image(img, c, 48, 36, lp, atts[a], 2.0f, 20.0f, o.ambient);
        free(img);
        kdrt_camera_release(c);
        kdrt_tree_release(t);
    }
}

/* A spot light over the plane: inside its cone every pixel is the Phong value times
 * cos(angle to the axis)^exponent, outside it only the ambient term, and only points inside the
 * cone send shadow rays; with an occluder under the light, the points in its shadow get the
 * ambient term only. */
static void test_spot_plane(void **state)
{
    (void)state;
    const float lp[3] = {0.3f, 2.0f, -0.2f}, att[3] = {1, 0, 0.1f}, axis[3] = {0.2f, -1.0f, 0.1f};
    const float cone = 0.75f, expo = 3.0f, intensity = 2.0f, shin = 20.0f;
    const uint32_t w = 48, h = 36;
    for (int occluded = 0; occluded < 2; occluded++) {
        kdrt_light l = plane_light(lp, att, intensity);
        l.type = KDRT_LIGHT_SPOT;
        memcpy(l.direction, axis, 12);
        l.cone_angle = cone;
        l.spot_exponent = expo;
        kdrt_scene *s = plane_scene_lit(&l, shin, true);
        /* the occluder: a square at y = 1 below the light, x in [0.15, 0.55], z in [-0.4, 0] */
        if (occluded) add_rect(s, 1, 1.0f, -0.4f, 0.0f, 0.15f, 0.55f, 1, KDRT_INVALID_ID);   /* z, then x */
        kdrt_tree *t = build(s);
        kdrt_camera *c = camera(0, 3, 3, 0, 0, 0, 60, w, h);
        kdrt_render_options o;
        kdrt_render_options_init(&o);
        o.max_depth = 0;
        kdrt_render_stats st;
        float *img = render(t, c, &o, &st);
        double a[3] = {axis[0], axis[1], axis[2]};
        normalize3(a);
        uint32_t inside = 0, outside = 0, shadowed = 0;
        for (uint32_t j = 0; j < h; j++)
            for (uint32_t i = 0; i < w; i++) {
                double o3[3], d[3], p[3], lit[3], amb[3], tl[3];
                pixel_ray(c, i, j, o3, d);
                double tt = -o3[1] / d[1];
                for (int k = 0; k < 3; k++) p[k] = o3[k] + tt * d[k];
                for (int k = 0; k < 3; k++) tl[k] = p[k] - lp[k];
                normalize3(tl);
                double cs = dot3(tl, a);   /* cos of the angle between the axis and light -> p */
                if (fabs(cs - cos(cone)) < 1e-4) continue;   /* on the cone's edge: either */
                bool in = cs > cos(cone);
                /* the occluder's shadow on the plane: the ray p -> light crosses y = 1 inside it */
                double u = (1.0 - p[1]) / (lp[1] - p[1]);
                double qx = p[0] + u * (lp[0] - p[0]), qz = p[2] + u * (lp[2] - p[2]);
                bool shade = occluded && qx > 0.15 && qx < 0.55 && qz > -0.4 && qz < 0.0;
                /* skip the occluder's own pixels and the shadow's edges */
                double uc = (1.0 - o3[1]) / d[1], cx = o3[0] + uc * d[0], cz = o3[2] + uc * d[2];
                if (occluded && cx > 0.14 && cx < 0.56 && cz > -0.41 && cz < 0.01) continue;
                if (occluded && (fabs(qx - 0.15) < 1e-3 || fabs(qx - 0.55) < 1e-3 || fabs(qz + 0.4) < 1e-3 ||
                                 fabs(qz) < 1e-3))
                    continue;
                phong_expect(p, o3, lp, att, intensity, shin, o.ambient, true, lit);
                phong_expect(p, o3, lp, att, intensity, shin, o.ambient, false, amb);
                double f = in && !shade ? pow(cs, expo) : 0.0;
                inside += in;
                outside += !in;
                shadowed += in && shade;
                const float *got = img + 3 * (j * w + i);
                for (int k = 0; k < 3; k++) {
                    double want = amb[k] + f * (lit[k] - amb[k]);
                    if (!near(got[k], want, 2e-4))
                        fail_msg("spot, occluder %d, pixel (%u,%u) ch %d: got %.6f want %.6f (cos %.5f)", occluded, i,
                                 j, k, (double)got[k], want, cs);
                }
            }
        /* the cone's edge crosses the image */
        if (!(inside > 200 && outside > 200)) fail_msg("inside %u outside %u", inside, outside);
        if (occluded) assert_true(shadowed > 10);
        /* shadow rays only from points inside the cone (the occluder's top is inside it too) */
        assert_true(st.shadow_rays >= inside && st.shadow_rays < inside + 200);
        free(img);
        kdrt_camera_release(c);
        kdrt_tree_release(t);
    }
}

/* min_contribution cuts a path whose weight falls below it: between two facing mirrors of
 * reflectivity 0.5 the n-th bounce has weight 0.5^n, so at min_contribution 0.6 no reflection
 * ray is traced, at 0.4 one per pixel, at 0.2 two and at 0.1 three (max_depth 10 is not what
 * stops them), and each further bounce only adds light. */
static void test_min_contribution(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    kdrt_material m;
    kdrt_material_init(&m);
    m.illum = 3;
    m.reflectivity = 0.5f;
    memcpy(m.diffuse, KD, sizeof KD);
    m.specular[0] = m.specular[1] = m.specular[2] = 1.0f;   /* untinted mirror: weight = 0.5 */
    uint32_t mm = add_material(s, &m);
    add_rect(s, 1, 0.0f, -10, 10, -10, 10, 1, mm);    /* floor mirror, facing up */
    add_rect(s, 1, 2.0f, -10, 10, -10, 10, -1, mm);   /* ceiling mirror, facing down */
    kdrt_light l;
    kdrt_light_init(&l);
    l.position[1] = 1.0f;
    assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_OK);
    kdrt_tree *t = build(s);
    kdrt_camera *c = camera(0, 1, 0, 0, 0, 0.3f, 30, 4, 4);   /* inside, looking down at a slant */
    const float mins[] = {0.6f, 0.4f, 0.2f, 0.1f};
    const uint64_t per_pixel[] = {0, 1, 2, 3};   /* 0.5 >= 0.4; 0.25 >= 0.2; 0.125 >= 0.1 */
    float *base = NULL;
    for (int k = 0; k < 4; k++) {
        kdrt_render_options o;
        kdrt_render_options_init(&o);
        o.max_depth = 10;
        o.shadows = 0;
        o.min_contribution = mins[k];
        kdrt_render_stats st;
        float *img = render(t, c, &o, &st);
        assert_int_equal(st.reflection_rays, per_pixel[k] * 16);
        if (k == 0) {
            base = img;
            continue;
        }
        /* each further bounce adds light: the image gets brighter, never darker */
        bool brighter = false;
        for (int i = 0; i < 48; i++) {
            assert_true(img[i] >= base[i] * 0.5f - 1e-6f);
            brighter |= img[i] > base[i] * 0.5f + 1e-4f;
        }
        assert_true(brighter);
        free(img);
    }
    free(base);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

/* A plane without a material is shaded with the scene's default material: the same Phong
 * values as test_phong_plane once the default is set to that test's material, and a job picks
 * up a changed default at its next restart. */
static void test_default_material(void **state)
{
    (void)state;
    const float lp[3] = {0.3f, 2.0f, -0.2f}, att[3] = {1, 0, 0};
    kdrt_scene *s = plane_scene_of(lp, att, 2.0f, 20.0f, false);
    kdrt_tree *t = build(s);
    kdrt_camera *c = camera(0, 3, 3, 0, 0, 0, 60, 24, 18);
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    o.max_depth = 0;
    /* a job started with the initial default, to be restarted after the change */
    kdrt_job_options jo;
    kdrt_job_options_init(&jo);
    jo.render = o;
    kdrt_job *job = NULL;
    assert_int_equal(kdrt_job_start(t, c, &jo, NULL, NULL, &job), KDRT_OK);
    assert_int_equal(kdrt_job_wait(job), KDRT_OK);

    kdrt_material m, back;
    kdrt_material_init(&m);
    memcpy(m.diffuse, KD, sizeof KD);
    memcpy(m.specular, KS, sizeof KS);
    m.shininess = 20.0f;
    assert_int_equal(kdrt_scene_set_default_material(s, &m), KDRT_OK);
    assert_int_equal(kdrt_scene_get_default_material(s, &back), KDRT_OK);
    assert_memory_equal(&m, &back, sizeof m);
    kdrt_render_stats st;
    float *img = render(t, c, &o, &st);
    assert_int_equal(kdrt_job_restart(job, NULL, NULL), KDRT_OK);
    assert_int_equal(kdrt_job_wait(job), KDRT_OK);
    float *jimg = malloc(24 * 18 * 3 * sizeof(float));
    assert_non_null(jimg);
    assert_int_equal(kdrt_job_copy_image(job, jimg, NULL, NULL), KDRT_OK);
    assert_memory_equal(img, jimg, 24 * 18 * 3 * sizeof(float));
    check_phong_image(img, c, 24, 18, lp, att, 2.0f, 20.0f, o.ambient);
    m.diffuse[0] = NAN;
    assert_int_equal(kdrt_scene_set_default_material(s, &m), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_set_default_material(NULL, &back), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_set_default_material(s, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_get_default_material(NULL, &back), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_get_default_material(s, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_get_default_material(s, &back), KDRT_OK);
    assert_true(back.diffuse[0] == KD[0]);   /* the rejected material changed nothing */
    free(jimg);
    free(img);
    kdrt_job_destroy(job);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

/* Fall-off alone: the same point under a light at distance d gets 1/(a + b d + c d^2). */
static void test_falloff_terms(void **state)
{
    (void)state;
    const float atts[3][3] = {{2, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    for (int a = 0; a < 3; a++) {
        float ratio[2];
        for (int k = 0; k < 2; k++) {
            const float lp[3] = {0, k ? 4.0f : 2.0f, 0};
            kdrt_tree *t = build(plane_scene(lp, atts[a], 1.0f, 20.0f));
            /* Look straight down from the light's side: the image centre is the point below. */
            kdrt_camera *c = camera(0, 1, 0.001f, 0, 0, 0, 10, 1, 1);
            kdrt_render_options o;
            kdrt_render_options_init(&o);
            o.ambient[0] = o.ambient[1] = o.ambient[2] = 0.0f;
            float *img = render(t, c, &o, NULL);
            ratio[k] = img[0];
            free(img);
            kdrt_camera_release(c);
            kdrt_tree_release(t);
        }
        /* d = 2 and d = 4, N.L ~ 1: constant, 1/d, 1/d^2 fall-off. */
        double want = a == 0 ? 1.0 : a == 1 ? 2.0 : 4.0;
        assert_true(near(ratio[0] / ratio[1], want, 1e-3));
    }
}

/* An occluder between light and plane: points in its shadow get the ambient term only. */
static void test_shadow_ambient_only(void **state)
{
    (void)state;
    const float lp[3] = {0, 2.5f, 0}, att[3] = {1, 0, 0};
    kdrt_scene *s = plane_scene(lp, att, 1.0f, 20.0f);
    add_rect(s, 1, 1.0f, -0.3f, 0.3f, -0.3f, 0.3f, 1, KDRT_INVALID_ID);
    kdrt_tree *t = build(s);
    kdrt_camera *c = camera(0, 4, 4, 0, 0, 0, 50, 64, 48);
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    o.max_depth = 0;
    float *img = render(t, c, &o, NULL);
    int shadowed = 0, lit = 0;
    for (uint32_t j = 0; j < 48; j++)
        for (uint32_t i = 0; i < 64; i++) {
            double o3[3], d[3], p[3], want[3];
            pixel_ray(c, i, j, o3, d);
            double to = (1.0 - o3[1]) / d[1];   /* the occluder's plane y = 1 */
            double ox = o3[0] + to * d[0], oz = o3[2] + to * d[2];
            if (fabs(ox) < 0.31 && fabs(oz) < 0.31) continue;   /* sees the occluder */
            double tt = -o3[1] / d[1];
            for (int k = 0; k < 3; k++) p[k] = o3[k] + tt * d[k];
            /* Where the segment to the light crosses y = 1. */
            double sgm = (1.0 - p[1]) / (lp[1] - p[1]);
            double qx = p[0] + sgm * (lp[0] - p[0]), qz = p[2] + sgm * (lp[2] - p[2]);
            double m = fmax(fabs(qx), fabs(qz));
            if (fabs(m - 0.3) < 0.01) continue;   /* shadow edge: not decidable per pixel */
            bool in_light = m > 0.3;
            phong_expect(p, o3, lp, att, 1.0f, 20.0f, o.ambient, in_light, want);
            const float *got = img + 3 * (j * 64 + i);
            for (int k = 0; k < 3; k++) assert_true(near(got[k], want[k], 2e-4));
            if (in_light) lit++;
            else shadowed++;
        }
    assert_true(shadowed > 50 && lit > 500);
    /* Without shadows the same points are lit. */
    o.shadows = 0;
    float *img2 = render(t, c, &o, NULL);
    assert_true(memcmp(img, img2, 64 * 48 * 3 * sizeof(float)) != 0);
    free(img);
    free(img2);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

/* Far from the origin (coordinates ~3e4, where a float's ulp is ~0.004) a fixed epsilon would
 * let shadow rays hit their own plane; the offset scaled to the hit's magnitude must not. */
static void test_no_self_shadowing_far_away(void **state)
{
    (void)state;
    const double T[3] = {3e4, 5e3, -2e4};
    kdrt_scene *s = new_scene();
    kdrt_material m;
    kdrt_material_init(&m);
    memcpy(m.diffuse, KD, sizeof KD);
    uint32_t mat = add_material(s, &m);
    add_rect(s, 1, (float)T[1], (float)T[2] - 50, (float)T[2] + 50, (float)T[0] - 50, (float)T[0] + 50, 1, mat);
    kdrt_light l;
    kdrt_light_init(&l);
    const float lp[3] = {(float)T[0] + 1.0f, (float)T[1] + 8.0f, (float)T[2] - 2.0f};
    memcpy(l.position, lp, sizeof lp);
    memcpy(l.color, LCOL, 12);
    assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_OK);
    kdrt_tree *t = build(s);
    kdrt_camera *c = camera((float)T[0], (float)T[1] + 6, (float)T[2] + 6, (float)T[0], (float)T[1],
                            (float)T[2], 60, 40, 30);
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    float *img = render(t, c, &o, NULL);
    for (uint32_t j = 0; j < 30; j++)
        for (uint32_t i = 0; i < 40; i++) {
            double o3[3], d[3];
            pixel_ray(c, i, j, o3, d);
            double tt = (T[1] - o3[1]) / d[1];
            double p[3] = {o3[0] + tt * d[0], T[1], o3[2] + tt * d[2]};
            double lv[3] = {lp[0] - p[0], lp[1] - p[1], lp[2] - p[2]};
            normalize3(lv);
            double want = KD[0] * (o.ambient[0] + LCOL[0] * lv[1]);   /* no specular, no fall-off */
            float got = img[3 * (j * 40 + i)];
            if (!near(got, want, 1e-2)) fail_msg("pixel (%u,%u): got %.5f want %.5f", i, j, (double)got, want);
        }
    free(img);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

/* Per-vertex normals replace the geometric normal in the shading: a flat quad whose vertex
 * normals all lean by the same angle is lit as a plane with that normal. */
static void test_vertex_normals(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    kdrt_material m;
    kdrt_material_init(&m);
    memcpy(m.diffuse, KD, sizeof KD);
    uint32_t mat = add_material(s, &m);
    const float pos[12] = {-10, 0, 10, 10, 0, 10, 10, 0, -10, -10, 0, -10};
    const float nl[3] = {0.5f, 0.8660254f, 0.0f};
    const float nrm[12] = {nl[0], nl[1], nl[2], nl[0], nl[1], nl[2], nl[0], nl[1], nl[2], nl[0], nl[1], nl[2]};
    const uint32_t idx[6] = {0, 1, 2, 0, 2, 3};
    assert_int_equal(kdrt_scene_add_mesh(s, pos, 4, idx, 2, nrm, NULL, mat, NULL), KDRT_OK);
    kdrt_light l;
    kdrt_light_init(&l);
    l.position[0] = 4.0f;
    l.position[1] = 3.0f;
    assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_OK);
    kdrt_tree *t = build(s);
    kdrt_camera *c = camera(0, 3, 3, 0, 0, 0, 50, 32, 24);
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    float *img = render(t, c, &o, NULL);
    for (uint32_t j = 0; j < 24; j++)
        for (uint32_t i = 0; i < 32; i++) {
            double o3[3], d[3];
            pixel_ray(c, i, j, o3, d);
            double tt = -o3[1] / d[1];
            double p[3] = {o3[0] + tt * d[0], 0, o3[2] + tt * d[2]};
            double lv[3] = {l.position[0] - p[0], l.position[1] - p[1], l.position[2] - p[2]};
            normalize3(lv);
            double ndl = fmax(0.0, lv[0] * nl[0] + lv[1] * nl[1] + lv[2] * nl[2]);
            double want = KD[1] * (o.ambient[1] + ndl);
            float got = img[3 * (j * 32 + i) + 1];
            if (!near(got, want, 2e-4)) fail_msg("pixel (%u,%u): got %.5f want %.5f", i, j, (double)got, want);
        }
    free(img);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

/* Emissive triangles are area lights next to the scene's other lights: a plane under a point
 * light and an emissive panel gets the sum of what each gives alone; a KDRT_LIGHT_TRIANGLES
 * light of the panel's material scales the panel (intensity 2: twice its light) instead of adding
 * it a second time. */
static void test_emitters_with_lights(void **state)
{
    (void)state;
    float *img[4];
    kdrt_render_stats st[4];
    for (int k = 0; k < 4; k++) {   /* 0: both, 1: point only, 2: panel only, 3: point + panel x2 */
        kdrt_scene *s = new_scene();
        kdrt_material m, e;
        kdrt_material_init(&m);
        kdrt_material_init(&e);
        float glow = k == 1 ? 0.0f : 3.0f;
        e.emission[0] = e.emission[1] = e.emission[2] = glow;
        uint32_t grey = add_material(s, &m), em = add_material(s, &e);
        add_rect(s, 1, 0.0f, -5, 5, -5, 5, 1, grey);
        add_rect(s, 1, 2.5f, -0.5f, 0.5f, -0.5f, 0.5f, -1, em);
        kdrt_light l;
        kdrt_light_init(&l);
        l.position[0] = 1.5f;
        l.position[1] = 2.0f;
        if (k != 2) assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_OK);
        if (k == 3) {
            kdrt_light tl;
            kdrt_light_init(&tl);
            tl.type = KDRT_LIGHT_TRIANGLES;
            tl.material = em;
            tl.intensity = 2.0f;
            assert_int_equal(kdrt_scene_add_light(s, &tl, NULL), KDRT_OK);
        }
        kdrt_tree *t = build(s);
        kdrt_camera *c = camera(2.5f, 1.8f, 2.5f, 0, 0, 0, 60, 32, 32);
        kdrt_render_options o;
        kdrt_render_options_init(&o);
        o.area_light_samples = 16;
        o.ambient[0] = o.ambient[1] = o.ambient[2] = 0.0f;
        img[k] = render(t, c, &o, &st[k]);
        kdrt_camera_release(c);
        kdrt_tree_release(t);
    }
    /* the panel's 16 samples per lit point are traced with the point light there too */
    assert_true(st[0].shadow_rays == st[1].shadow_rays + st[2].shadow_rays);
    assert_true(st[3].shadow_rays == st[0].shadow_rays);
    int lit = 0;
    for (int i = 0; i < 32 * 32 * 3; i++) {
        float point = img[1][i], panel = img[2][i];
        if (panel > 1e-3f && point > 1e-3f) lit++;
        assert_true(fabsf(img[0][i] - (point + panel)) <= 1e-5f * (1.0f + point + panel));
        assert_true(fabsf(img[3][i] - (point + 2.0f * panel)) <= 1e-5f * (1.0f + point + panel));
    }
    assert_true(lit > 500);
    for (int k = 0; k < 4; k++) free(img[k]);
}

/* ---------------------------------------------------------------------------------------- */
/* Mirror, refraction, total internal reflection                                             */

static void test_mirror(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    kdrt_material mm;
    kdrt_material_init(&mm);
    mm.illum = 3;
    mm.diffuse[0] = mm.diffuse[1] = mm.diffuse[2] = 0.0f;
    mm.reflectivity = 1.0f;
    uint32_t mirror = add_material(s, &mm), red = flat_material(s, 1, 0, 0);
    add_rect(s, 1, 0.0f, -100, 100, -100, 100, 1, mirror);          /* floor y = 0 */
    add_rect(s, 2, -2.0f, -0.5f, 0.5f, 0.2f, 1.2f, 1, red);        /* x in [-.5,.5], y in [.2,1.2] */
    kdrt_tree *t = build(s);
    kdrt_camera *c = camera(0, 0.7f, 3, 0, 0.2f, -2, 50, 64, 64);
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    o.background[2] = 0.5f;
    float *img = render(t, c, &o, NULL);
    int reflected = 0;
    for (uint32_t j = 0; j < 64; j++)
        for (uint32_t i = 0; i < 64; i++) {
            double o3[3], d[3];
            pixel_ray(c, i, j, o3, d);
            int want = 0;   /* 0 background, 1 red; -1 too close to an edge */
            double tz = (-2.0 - o3[2]) / d[2];
            double x = o3[0] + tz * d[0], y = o3[1] + tz * d[1];
            bool direct = y > 0;
            if (direct) {
                if (fabs(fabs(x) - 0.5) < 0.01 || fabs(y - 0.2) < 0.01 || fabs(y - 1.2) < 0.01) want = -1;
                else want = fabs(x) < 0.5 && y > 0.2 && y < 1.2;
            } else {
                /* Mirror image: R = D - 2(D.N)N flips y; equivalently the target reflected in y=0. */
                double tf = -o3[1] / d[1];
                double p[3] = {o3[0] + tf * d[0], 0, o3[2] + tf * d[2]}, r[3] = {d[0], -d[1], d[2]};
                double t2 = (-2.0 - p[2]) / r[2];
                double rx = p[0] + t2 * r[0], ry = p[1] + t2 * r[1];
                if (fabs(fabs(rx) - 0.5) < 0.01 || fabs(ry - 0.2) < 0.01 || fabs(ry - 1.2) < 0.01) want = -1;
                else want = t2 > 0 && fabs(rx) < 0.5 && ry > 0.2 && ry < 1.2;
                if (want == 1) reflected++;
            }
            if (want < 0) continue;
            const float *g = img + 3 * (j * 64 + i);
            if (want) assert_true(g[0] == 1.0f && g[1] == 0.0f && g[2] == 0.0f);
            else assert_true(g[0] == 0.0f && g[1] == 0.0f && g[2] == 0.5f);
        }
    assert_true(reflected > 30);
    free(img);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

static kdrt_material glass(float ior)
{
    kdrt_material m;
    kdrt_material_init(&m);
    m.illum = 6;
    m.diffuse[0] = m.diffuse[1] = m.diffuse[2] = 0.0f;
    m.transparency = 1.0f;
    m.ior = ior;
    return m;
}

/* Snell refraction with eta = n1/n2 through the plane with unit normal n facing the ray. */
static bool snell(const double d[3], const double n[3], double eta, double t[3])
{
    double ci = -dot3(d, n), s2 = eta * eta * (1 - ci * ci);
    if (s2 > 1) return false;
    for (int k = 0; k < 3; k++) t[k] = eta * d[k] + (eta * ci - sqrt(1 - s2)) * n[k];
    return true;
}

/* A glass slab z in [-1, 0] in front of a red (x > 0) / blue (x < 0) wall at z = -3: the edge
 * appears shifted by the slab's lateral Snell offset. */
static void test_refraction_slab(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    kdrt_material g = glass(1.5f);
    uint32_t gm = add_material(s, &g), red = flat_material(s, 1, 0, 0), blue = flat_material(s, 0, 0, 1);
    add_rect(s, 2, 0.0f, -50, 50, -50, 50, 1, gm);     /* front face, outward +z */
    add_rect(s, 2, -1.0f, -50, 50, -50, 50, -1, gm);   /* back face, outward -z */
    add_rect(s, 2, -3.0f, 0, 50, -50, 50, 1, red);
    add_rect(s, 2, -3.0f, -50, 0, -50, 50, 1, blue);
    kdrt_tree *t = build(s);
    kdrt_camera *c = camera(-2.0f, 0.3f, 2.0f, 0.3f, 0, -3, 40, 64, 32);
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    kdrt_render_stats st;
    float *img = render(t, c, &o, &st);
    assert_int_equal(st.refraction_rays, 2 * 64 * 32);
    int shifted = 0, checked = 0;
    const double nz[3] = {0, 0, 1};
    for (uint32_t j = 0; j < 32; j++)
        for (uint32_t i = 0; i < 64; i++) {
            double o3[3], d[3], t1[3] = {0, 0, 0}, t2[3] = {0, 0, 0};
            pixel_ray(c, i, j, o3, d);
            double a = -o3[2] / d[2];
            double p1[3] = {o3[0] + a * d[0], o3[1] + a * d[1], 0};
            assert_true(snell(d, nz, 1.0 / 1.5, t1));
            double b = -1.0 / t1[2];
            double p2[3] = {p1[0] + b * t1[0], p1[1] + b * t1[1], -1};
            assert_true(snell(t1, nz, 1.5, t2));   /* leaving: back face normal turned to +z */
            double cc = -2.0 / t2[2];
            double x = p2[0] + cc * t2[0];
            double straight = o3[0] + (-3.0 - o3[2]) / d[2] * d[0];
            if (fabs(x) < 0.02) continue;
            bool want_red = x > 0;
            if (fabs(straight) > 0.02 && (straight > 0) != want_red) shifted++;
            const float *gp = img + 3 * (j * 64 + i);
            if (want_red) assert_true(gp[0] == 1.0f && gp[2] == 0.0f);
            else assert_true(gp[0] == 0.0f && gp[2] == 1.0f);
            checked++;
        }
    assert_true(checked > 1500);
    assert_true(shifted >= 32);   /* the edge moved by at least one pixel column */
    free(img);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

/* Where a camera ray lands on the plane z = zw after the parallel interfaces z = zs[k] (front to
 * back), bending by eta[k] = n1/n2 at each: false on total internal reflection. */
static bool through_layers(const double o[3], const double d0[3], const double *zs, const double *eta, int layers,
                           double zw, double *x)
{
    const double nz[3] = {0, 0, 1};
    double p[3] = {o[0], o[1], o[2]}, d[3] = {d0[0], d0[1], d0[2]};
    for (int k = 0; k < layers; k++) {
        double a = (zs[k] - p[2]) / d[2], t[3];
        for (int c = 0; c < 3; c++) p[c] += a * d[c];
        p[2] = zs[k];
        if (!snell(d, nz, eta[k], t)) return false;
        memcpy(d, t, sizeof t);
    }
    *x = p[0] + (zw - p[2]) / d[2] * d[0];
    return true;
}

/* Every pixel of a 64 x 32 render through c of layers in front of the red (x > 0) / blue (x < 0)
 * wall at z = zw shows the colour the layers with eta predict (pixels within 0.02 of the edge
 * skipped), and the prediction with other_eta differs in at least 32 of them (the test can tell
 * the two models apart). */
static void check_layers(const kdrt_camera *c, const float *img, const double *zs, const double *eta,
                         const double *other_eta, int layers, double zw, const char *what)
{
    int differs = 0, checked = 0;
    for (uint32_t j = 0; j < 32; j++)
        for (uint32_t i = 0; i < 64; i++) {
            double o3[3], d[3], x, xo;
            pixel_ray(c, i, j, o3, d);
            if (!through_layers(o3, d, zs, eta, layers, zw, &x) || fabs(x) < 0.02) continue;
            if (through_layers(o3, d, zs, other_eta, layers, zw, &xo) && fabs(xo) > 0.02 && (xo > 0) != (x > 0))
                differs++;
            const float *gp = img + 3 * (j * 64 + i);
            if (x > 0 ? !(gp[0] == 1.0f && gp[2] == 0.0f) : !(gp[0] == 0.0f && gp[2] == 1.0f))
                fail_msg("%s: pixel (%u,%u) is (%g, %g, %g), expected %s", what, i, j, (double)gp[0], (double)gp[1],
                         (double)gp[2], x > 0 ? "red" : "blue");
            checked++;
        }
    assert_true(checked > 1500);
    if (differs < 32) fail_msg("%s: the two models differ in only %d pixels", what, differs);
}

/* Nested media: a glass block (ior 1.5, z in [-3, 0]) holding a water layer (ior 1.33, z in
 * [-2.5, -0.5]), before the red (x > 0) / blue (x < 0) wall at z = -5. The rays bend by 1/1.5,
 * 1.5/1.33, 1.33/1.5 and 1.5/1 at the four faces; taking each face by its side alone (air/glass,
 * air/water, water/air, glass/air: no media stack) would bend them less in the water and move
 * the edge by pixels. */
static void test_nested_media(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    kdrt_material g = glass(1.5f), wtr = glass(1.33f);
    uint32_t gm = add_material(s, &g), wm = add_material(s, &wtr);
    uint32_t red = flat_material(s, 1, 0, 0), blue = flat_material(s, 0, 0, 1);
    add_rect(s, 2, 0.0f, -50, 50, -50, 50, 1, gm);      /* glass front, outward +z */
    add_rect(s, 2, -0.5f, -50, 50, -50, 50, 1, wm);     /* water front, outward +z */
    add_rect(s, 2, -2.5f, -50, 50, -50, 50, -1, wm);    /* water back, outward -z */
    add_rect(s, 2, -3.0f, -50, 50, -50, 50, -1, gm);    /* glass back, outward -z */
    add_rect(s, 2, -5.0f, 0, 50, -50, 50, 1, red);
    add_rect(s, 2, -5.0f, -50, 0, -50, 50, 1, blue);
    kdrt_tree *t = build(s);
    kdrt_camera *c = camera(-3.5f, 0.3f, 2.0f, 0.5f, 0, -5.0f, 40, 64, 32);
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    kdrt_render_stats st;
    float *img = render(t, c, &o, &st);
    assert_int_equal(st.refraction_rays, 4 * 64 * 32);
    const double zs[4] = {0, -0.5, -2.5, -3.0};
    const double stacked[4] = {1 / 1.5, 1.5 / 1.33, 1.33 / 1.5, 1.5};   /* with the media stack */
    const double by_side[4] = {1 / 1.5, 1 / 1.33, 1.33, 1.5};           /* each face alone */
    check_layers(c, img, zs, stacked, by_side, 4, -5.0, "glass holding water");
    free(img);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

/* Overlapping media: glass A (z in [-1, 0]) and water B (z in [-1.5, -0.5]) overlap in [-1, -0.5],
 * then a separate glass slab C (z in [-2.5, -2]) before the red / blue wall at z = -5. The medium
 * entered last wins the overlap: leaving A inside B bends nothing (eta 1) and takes A off the
 * stack, so leaving B goes into air and C bends as a slab in air. Keeping A on the stack (the
 * first version) made C "glass in glass" and left the last air segment bent. */
static void test_overlapping_media(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    kdrt_material g = glass(1.5f), wtr = glass(1.33f), g2 = glass(1.5f);
    uint32_t am = add_material(s, &g), bm = add_material(s, &wtr), cm = add_material(s, &g2);
    uint32_t red = flat_material(s, 1, 0, 0), blue = flat_material(s, 0, 0, 1);
    add_rect(s, 2, 0.0f, -50, 50, -50, 50, 1, am);
    add_rect(s, 2, -1.0f, -50, 50, -50, 50, -1, am);
    add_rect(s, 2, -0.5f, -50, 50, -50, 50, 1, bm);
    add_rect(s, 2, -1.5f, -50, 50, -50, 50, -1, bm);
    add_rect(s, 2, -2.0f, -50, 50, -50, 50, 1, cm);
    add_rect(s, 2, -2.5f, -50, 50, -50, 50, -1, cm);
    add_rect(s, 2, -5.0f, 0, 50, -50, 50, 1, red);
    add_rect(s, 2, -5.0f, -50, 0, -50, 50, 1, blue);
    kdrt_tree *t = build(s);
    kdrt_camera *c = camera(-3.5f, 0.3f, 2.0f, 0.5f, 0, -5.0f, 40, 64, 32);
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    o.max_depth = 16;
    float *img = render(t, c, &o, NULL);
    const double zs[6] = {0, -0.5, -1.0, -1.5, -2.0, -2.5};
    const double want_eta[6] = {1 / 1.5, 1.5 / 1.33, 1.0, 1.33, 1 / 1.5, 1.5};
    const double kept_eta[6] = {1 / 1.5, 1.5 / 1.33, 1.5 / 1.33, 1.33 / 1.5, 1.0, 1.0};   /* A kept */
    check_layers(c, img, zs, want_eta, kept_eta, 6, -5.0, "overlapping glass and water");
    free(img);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

/* Looking up from inside glass (ior 1.5) at its flat surface: rays steeper than the critical
 * angle asin(1/1.5) leave and see the red ceiling; flatter ones are totally reflected down to
 * the blue floor. */
static void test_total_internal_reflection(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    kdrt_material g = glass(1.5f);
    uint32_t gm = add_material(s, &g), red = flat_material(s, 1, 0, 0), blue = flat_material(s, 0, 0, 1);
    add_rect(s, 1, 0.0f, -1000, 1000, -1000, 1000, 1, gm);   /* glass below, outward +y */
    add_rect(s, 1, 2.0f, -1e5f, 1e5f, -1e5f, 1e5f, -1, red);
    add_rect(s, 1, -3.0f, -1e5f, 1e5f, -1e5f, 1e5f, 1, blue);
    kdrt_tree *t = build(s);
    kdrt_camera *c = camera(0, -1, 0, 1, 0, 0, 80, 16, 96);
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    kdrt_render_stats st;
    float *img = render(t, c, &o, &st);
    double crit = asin(1.0 / 1.5) * 180.0 / M_PI;
    int tir = 0, out = 0;
    for (uint32_t j = 0; j < 96; j++)
        for (uint32_t i = 0; i < 16; i++) {
            double o3[3], d[3];
            pixel_ray(c, i, j, o3, d);
            if (d[1] < 0.05) continue;   /* looks down at the floor directly */
            double theta = acos(d[1]) * 180.0 / M_PI;   /* incidence angle from the normal */
            if (fabs(theta - crit) < 0.3) continue;
            const float *gp = img + 3 * (j * 16 + i);
            if (theta > crit) {
                assert_true(gp[2] == 1.0f && gp[0] == 0.0f);
                tir++;
            } else {
                assert_true(gp[0] == 1.0f && gp[2] == 0.0f);
                out++;
            }
        }
    assert_true(tir > 100 && out > 100);
    assert_true(st.reflection_rays > 0 && st.refraction_rays > 0);
    free(img);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

/* ---------------------------------------------------------------------------------------- */
/* A small scene with edges, shadows, a mirror and glass for the AA and determinism tests    */

/* with_glass adds a thin glass pane, whose edge-on silhouette and light slivers are thinner
 * than a pixel (features the corner-based adaptive test cannot see, by design). */
static kdrt_tree *edge_scene_with(bool with_glass)
{
    kdrt_scene *s = new_scene();
    kdrt_material m;
    kdrt_material_init(&m);
    m.specular[0] = m.specular[1] = m.specular[2] = 0.2f;
    m.shininess = 30;
    uint32_t grey = add_material(s, &m);
    m.diffuse[0] = 0.9f;
    m.diffuse[1] = 0.2f;
    m.diffuse[2] = 0.1f;
    uint32_t redm = add_material(s, &m);
    kdrt_material mir;
    kdrt_material_init(&mir);
    mir.illum = 3;
    mir.diffuse[0] = mir.diffuse[1] = mir.diffuse[2] = 0.1f;
    mir.specular[0] = mir.specular[1] = mir.specular[2] = 0.8f;
    mir.reflectivity = 0.8f;
    uint32_t mirror = add_material(s, &mir);
    kdrt_material gl = glass(1.4f);
    uint32_t gm = add_material(s, &gl);
    add_rect(s, 1, 0.0f, -3, 3, -3, 3, 1, grey);
    add_rect(s, 2, -1.5f, -1.5f, 1.5f, 0, 2, 1, mirror);
    /* A tilted red card and a glass pane. */
    const float a[3] = {-1.0f, 0.2f, 0.0f}, b[3] = {0.0f, 0.2f, 0.5f}, cc[3] = {-0.2f, 1.3f, 0.3f},
                d[3] = {-1.1f, 1.2f, -0.1f};
    add_quad(s, a, b, cc, d, redm);
    if (with_glass) {
        add_rect(s, 0, 0.8f, 0.0f, 1.0f, -0.5f, 0.8f, 1, gm);
        add_rect(s, 0, 0.7f, 0.0f, 1.0f, -0.5f, 0.8f, -1, gm);
    }
    kdrt_light l;
    kdrt_light_init(&l);
    l.position[0] = 1.5f;
    l.position[1] = 3.0f;
    l.position[2] = 2.0f;
    assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_OK);
    return build(s);
}

static kdrt_tree *edge_scene(void) { return edge_scene_with(true); }

static double rms(const float *a, const float *b, size_t n)
{
    double s = 0;
    for (size_t i = 0; i < n; i++) {
        double x = fmin(fmax(a[i], 0), 1) - fmin(fmax(b[i], 0), 1);
        s += x * x;
    }
    return sqrt(s / (double)n);
}

static void test_determinism_threads_schedules(void **state)
{
    (void)state;
    kdrt_tree *t = edge_scene();
    kdrt_camera *c = camera(0.5f, 1.5f, 3.5f, 0, 0.5f, 0, 55, 70, 50);
    const int modes[3] = {KDRT_AA_ADAPTIVE, KDRT_AA_JITTER, KDRT_AA_OFF};
    for (int m = 0; m < 3; m++) {
        kdrt_render_options o;
        kdrt_render_options_init(&o);
        o.aa_mode = modes[m];
        o.aa_grid = 3;
        o.seed = 42;
        o.threads = 1;
        o.schedule = KDRT_SCHEDULE_STATIC;
        kdrt_render_stats st0, st;
        float *ref = render(t, c, &o, &st0);
        const struct { int32_t threads, schedule; uint32_t chunk, tile; } v[] = {
            {2, KDRT_SCHEDULE_STATIC, 0, 16}, {2, KDRT_SCHEDULE_DYNAMIC, 1, 7},
            {2, KDRT_SCHEDULE_GUIDED, 3, 32}, {3, KDRT_SCHEDULE_DYNAMIC, 0, 1}, {0, KDRT_SCHEDULE_GUIDED, 0, 70}};
        for (size_t k = 0; k < sizeof v / sizeof v[0]; k++) {
            o.threads = v[k].threads;
            o.schedule = v[k].schedule;
            o.chunk = v[k].chunk;
            o.tile_size = v[k].tile;
            float *img = render(t, c, &o, &st);
            assert_memory_equal(ref, img, 70 * 50 * 3 * sizeof(float));
            assert_int_equal(st.primary_rays, st0.primary_rays);
            assert_int_equal(st.supersample_rays, st0.supersample_rays);
            assert_int_equal(st.shadow_rays, st0.shadow_rays);
            assert_int_equal(st.reflection_rays, st0.reflection_rays);
            assert_int_equal(st.refraction_rays, st0.refraction_rays);
            free(img);
        }
        /* Jitter depends on the seed. */
        if (modes[m] == KDRT_AA_JITTER) {
            o.seed = 43;
            float *img = render(t, c, &o, NULL);
            assert_true(memcmp(ref, img, 70 * 50 * 3 * sizeof(float)) != 0);
            free(img);
        }
        free(ref);
    }
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

static void test_tiles_match_full_frame(void **state)
{
    (void)state;
    kdrt_tree *t = edge_scene();
    const uint32_t W = 61, H = 47;
    kdrt_camera *c = camera(0.5f, 1.5f, 3.5f, 0, 0.5f, 0, 55, W, H);
    const int modes[3] = {KDRT_AA_ADAPTIVE, KDRT_AA_JITTER, KDRT_AA_UNIFORM};
    for (int m = 0; m < 3; m++) {
        kdrt_render_options o;
        kdrt_render_options_init(&o);
        o.aa_mode = modes[m];
        o.aa_grid = 2;
        o.aa_threshold = 0.05f;
        float *full = render(t, c, &o, NULL);
        const uint32_t r[][4] = {{0, 0, 20, 47}, {20, 0, 41, 9}, {20, 9, 13, 38}, {33, 9, 28, 38}, {60, 46, 1, 1}};
        for (size_t k = 0; k < sizeof r / sizeof r[0]; k++) {
            uint32_t x0 = r[k][0], y0 = r[k][1], w = r[k][2], h = r[k][3];
            float *tile = malloc((size_t)w * h * 3 * sizeof(float));
            o.tile_size = 5 + (uint32_t)k * 3;
            assert_int_equal(kdrt_render_tile(t, c, &o, x0, y0, w, h, tile, NULL), KDRT_OK);
            for (uint32_t j = 0; j < h; j++)
                assert_memory_equal(tile + 3 * (size_t)j * w, full + 3 * ((size_t)(y0 + j) * W + x0),
                                    3 * w * sizeof(float));
            free(tile);
        }
        float dummy[3];
        assert_int_equal(kdrt_render_tile(t, c, &o, 60, 0, 2, 1, dummy, NULL), KDRT_ERR_INVALID_ARGUMENT);
        assert_int_equal(kdrt_render_tile(t, c, &o, 0, 0, 0, 1, dummy, NULL), KDRT_ERR_INVALID_ARGUMENT);
        free(full);
    }
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

static void test_adaptive_supersampling(void **state)
{
    (void)state;
    kdrt_tree *t = edge_scene_with(false);
    const uint32_t W = 48, H = 40;
    const size_t N = (size_t)W * H * 3;
    kdrt_camera *c = camera(0.5f, 1.5f, 3.5f, 0, 0.5f, 0, 55, W, H);
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    o.aa_mode = KDRT_AA_UNIFORM;
    o.aa_grid = 16;
    float *ref = render(t, c, &o, NULL);

    const float thresholds[] = {0.5f, 0.25f, 0.1f, 0.05f, 0.02f, 0.005f};
    double err[6];
    uint64_t rays[6];
    for (int k = 0; k < 6; k++) {
        kdrt_render_options_init(&o);
        o.aa_mode = KDRT_AA_ADAPTIVE;
        o.aa_threshold = thresholds[k];
        o.aa_max_depth = 3;
        kdrt_render_stats st;
        float *img = render(t, c, &o, &st);
        err[k] = rms(img, ref, N);
        rays[k] = st.primary_rays + st.supersample_rays;
        print_message("adaptive threshold %.3f: rms %.5f, %llu camera rays, %llu pixels split\n",
                      (double)thresholds[k], err[k], (unsigned long long)rays[k],
                      (unsigned long long)st.pixels_supersampled);
        free(img);
        if (k) {
            assert_true(err[k] <= err[k - 1] * 1.02 + 1e-6);
            assert_true(rays[k] >= rays[k - 1]);
        }
    }
    assert_true(err[5] < 0.3 * err[0]);

    /* Uniform n x n needs far more rays for the error adaptive reaches at threshold 0.05. */
    double target = err[3];
    uint32_t n_match = 0;
    uint64_t uniform_rays = 0;
    for (uint32_t n = 1; n <= 12 && !n_match; n++) {
        kdrt_render_options_init(&o);
        o.aa_mode = KDRT_AA_UNIFORM;
        o.aa_grid = n;
        kdrt_render_stats st;
        float *img = render(t, c, &o, &st);
        double e = rms(img, ref, N);
        print_message("uniform %ux%u: rms %.5f, %llu camera rays\n", n, n, e,
                      (unsigned long long)(st.primary_rays + st.supersample_rays));
        if (e <= target) {
            n_match = n;
            uniform_rays = st.primary_rays + st.supersample_rays;
        }
        free(img);
    }
    assert_true(n_match > 0);
    assert_true(rays[3] * 3 < uniform_rays);
    free(ref);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

/* ---------------------------------------------------------------------------------------- */
/* Lights: area light soft shadows, emissive triangles, the default light                    */

static void test_area_and_emissive_lights(void **state)
{
    (void)state;
    /* The visible fraction of the light, image / image-without-shadows (ambient 0), is 0 or 1
     * under a point light (hard shadow) and takes values in between in the penumbra of a
     * parallelogram light or of emissive triangles (soft shadows). */
    for (int kind = 0; kind < 3; kind++) {
        kdrt_scene *s = new_scene();
        kdrt_material m;
        kdrt_material_init(&m);
        uint32_t grey = add_material(s, &m);
        add_rect(s, 1, 0.0f, -5, 5, -5, 5, 1, grey);
        add_rect(s, 1, 1.0f, -0.3f, 0.3f, -0.3f, 0.3f, 1, grey);
        kdrt_light l;
        kdrt_light_init(&l);
        if (kind == 0) {
            l.type = KDRT_LIGHT_AREA;
            l.position[0] = -0.5f;
            l.position[1] = 2.5f;
            l.position[2] = -0.5f;
            l.edge_u[0] = 1.0f;
            l.edge_v[2] = 1.0f;
            assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_OK);
        } else if (kind == 1) {
            kdrt_material e;
            kdrt_material_init(&e);
            e.emission[0] = e.emission[1] = e.emission[2] = 3.0f;
            uint32_t em = add_material(s, &e);
            add_rect(s, 1, 2.5f, -0.5f, 0.5f, -0.5f, 0.5f, -1, em);   /* no lights: auto area light */
        } else {
            l.position[1] = 2.5f;
            assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_OK);
        }
        kdrt_tree *t = build(s);
        kdrt_camera *c = camera(2.5f, 1.8f, 2.5f, 0, 0, 0, 60, 64, 64);
        kdrt_render_options o;
        kdrt_render_options_init(&o);
        o.area_light_samples = 64;
        o.ambient[0] = o.ambient[1] = o.ambient[2] = 0.0f;
        kdrt_render_stats st;
        float *img = render(t, c, &o, &st);
        o.shadows = 0;
        float *free_img = render(t, c, &o, NULL);
        int penumbra = 0, umbra = 0, lit = 0;
        for (size_t i = 0; i < 64 * 64; i++) {
            float b = free_img[3 * i];
            if (!(b > 1e-3f)) continue;
            float f = img[3 * i] / b;
            if (f < 0.01f) umbra++;
            else if (f > 0.999f) lit++;
            else if (f > 0.05f && f < 0.95f) penumbra++;
        }
        print_message("light kind %d: umbra %d, penumbra %d, lit %d pixels, %llu shadow rays\n", kind, umbra,
                      penumbra, lit, (unsigned long long)st.shadow_rays);
        assert_true(umbra >= 5 && lit >= 500);
        if (kind < 2) {
            assert_true(penumbra >= 20);
            assert_true(st.shadow_rays > 64 * 1000);   /* 64 samples per lit point */
        } else {
            assert_int_equal(penumbra, 0);
        }
        free(img);
        free(free_img);
        kdrt_camera_release(c);
        kdrt_tree_release(t);
    }
    /* No lights, no emitters: the default headlight lights the plane. */
    kdrt_scene *s = new_scene();
    add_rect(s, 1, 0.0f, -5, 5, -5, 5, 1, KDRT_INVALID_ID);
    kdrt_tree *t = build(s);
    kdrt_camera *c = camera(0, 2, 2, 0, 0, 0, 40, 8, 8);
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    kdrt_render_stats st;
    float *img = render(t, c, &o, &st);
    assert_int_equal(st.shadow_rays, 64);
    assert_true(img[3 * (4 * 8 + 4)] > 0.3f);
    free(img);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

/* ---------------------------------------------------------------------------------------- */
/* Reference images (shared scenes)                                                          */

/* ---------------------------------------------------------------------------------------- */
/* Packets: kdrt_render() traces rays in packets (kdrt__trace_camera16 / 4); every colour and */
/* every ray count must be what kdrt__trace_camera gives one sample at a time.               */

static void packets_match_single(const kdrt_tree *t, const kdrt_camera *cam, const char *what)
{
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    o.threads = 1;
    o.aa_mode = KDRT_AA_OFF;
    kdrt__render_ctx ctx;
    memset(&ctx, 0, sizeof ctx);
    ctx.scene = kdrt_tree_scene(t);
    ctx.accel = kdrt__tree_accel(t);
    ctx.camera = *cam;
    ctx.opt = o;
    assert_int_equal(kdrt__render_ctx_init(&ctx), KDRT_OK);
    uint32_t w = cam->width, h = cam->height;
    /* the whole frame: kdrt_render against a per-pixel loop */
    kdrt_render_stats st;
    float *img = render(t, cam, &o, &st);
    kdrt__counters c1;
    memset(&c1, 0, sizeof c1);
    size_t bad = 0;
    for (uint32_t y = 0; y < h; y++)
        for (uint32_t x = 0; x < w; x++) {
            float rgb[3];
            c1.primary++;
            kdrt__trace_camera(&ctx, (float)x + 0.5f, (float)y + 0.5f, rgb, &c1);
            if (memcmp(rgb, img + 3 * ((size_t)y * w + x), sizeof rgb)) bad++;
        }
    assert_int_equal(c1.primary, st.primary_rays);
    assert_int_equal(c1.shadow, st.shadow_rays);
    assert_int_equal(c1.reflection, st.reflection_rays);
    assert_int_equal(c1.refraction, st.refraction_rays);
    /* random image points and lane masks */
    uint64_t z = 99;
    for (int k = 0; k < 4000; k++) {
        float x[4], y[4], rgb[12], one[3];
        int lanes = 1 + (int)(kdrt__mix64(z++) % 15);
        float cx = (float)(kdrt__mix64(z++) % w), cy = (float)(kdrt__mix64(z++) % h);
        for (int i = 0; i < 4; i++) {
            x[i] = cx + (float)(kdrt__mix64(z++) % 1000) * 0.004f;
            y[i] = cy + (float)(kdrt__mix64(z++) % 1000) * 0.004f;
        }
        kdrt__counters c4, cs;
        memset(&c4, 0, sizeof c4);
        memset(&cs, 0, sizeof cs);
        kdrt__trace_camera4(&ctx, x, y, lanes, rgb, &c4);
        for (int i = 0; i < 4; i++) {
            if (!((lanes >> i) & 1)) continue;
            kdrt__trace_camera(&ctx, x[i], y[i], one, &cs);
            if (memcmp(one, rgb + 3 * i, sizeof one)) bad++;
        }
        if (memcmp(&c4, &cs, sizeof cs)) bad++;
    }
    /* n x n samples per pixel (packets of four samples) against kdrt__sample_pixel, on a corner
     * of the frame */
    for (int mode = 0; mode < 2; mode++) {
        kdrt_render_options oa = o;
        oa.aa_mode = mode ? KDRT_AA_UNIFORM : KDRT_AA_JITTER;
        oa.aa_grid = mode ? 2 : 3;
        kdrt__render_ctx ca = ctx;
        ca.opt = oa;
        uint32_t tw = w < 24 ? w : 24, th = h < 16 ? h : 16;
        float *tile = malloc((size_t)tw * th * 3 * sizeof(float));
        assert_non_null(tile);
        kdrt_render_stats sa;
        assert_int_equal(kdrt_render_tile(t, cam, &oa, 0, 0, tw, th, tile, &sa), KDRT_OK);
        kdrt__counters cp;
        memset(&cp, 0, sizeof cp);
        for (uint32_t y = 0; y < th; y++)
            for (uint32_t x = 0; x < tw; x++) {
                float rgb[3];
                kdrt__sample_pixel(&ca, x, y, rgb, &cp);
                if (memcmp(rgb, tile + 3 * ((size_t)y * tw + x), sizeof rgb)) bad++;
            }
        if (cp.primary != sa.primary_rays || cp.supersample != sa.supersample_rays || cp.shadow != sa.shadow_rays ||
            cp.reflection != sa.reflection_rays || cp.refraction != sa.refraction_rays)
            bad++;
        free(tile);
    }
    print_message("%s: %ux%u frame, 4000 packets, jitter and uniform AA; %llu shadow / %llu reflection / "
                  "%llu refraction rays in the frame; %zu differences\n", what, w, h,
                  (unsigned long long)st.shadow_rays, (unsigned long long)st.reflection_rays,
                  (unsigned long long)st.refraction_rays, bad);
    assert_int_equal(bad, 0);
    assert_true(st.shadow_rays > 0);
    kdrt__render_ctx_free(&ctx);
    free(img);
}

static void test_packets_match_single_rays(void **state)
{
    (void)state;
    /* mirror, glass and a point light, then a spot and an area light added */
    kdrt_tree *t = edge_scene();
    kdrt_camera *c = camera(0.5f, 1.6f, 4.0f, 0.0f, 0.6f, 0.0f, 50.0f, 96, 64);
    packets_match_single(t, c, "edge scene, point light");
    kdrt_tree_release(t);
    kdrt_scene *s = new_scene();
    kdrt_material m;
    kdrt_material_init(&m);
    m.specular[0] = m.specular[1] = m.specular[2] = 0.3f;
    m.shininess = 20;
    uint32_t grey = add_material(s, &m);
    kdrt_material gl = glass(1.5f);
    uint32_t gm = add_material(s, &gl);
    kdrt_material e;
    kdrt_material_init(&e);
    e.emission[0] = e.emission[1] = e.emission[2] = 2.0f;
    uint32_t em = add_material(s, &e);
    add_rect(s, 1, 0.0f, -3, 3, -3, 3, 1, grey);
    add_rect(s, 1, 0.6f, -0.5f, 0.5f, -0.5f, 0.5f, 1, gm);
    add_rect(s, 1, 0.5f, -0.5f, 0.5f, -0.5f, 0.5f, -1, gm);
    add_rect(s, 2, -2.0f, -2, 2, 0, 2, 1, grey);
    add_rect(s, 1, 2.5f, -0.4f, 0.4f, -0.4f, 0.4f, -1, em);
    kdrt_light l;
    kdrt_light_init(&l);
    l.type = KDRT_LIGHT_SPOT;
    l.position[1] = 3.0f;
    l.direction[1] = -1.0f;
    l.cone_angle = 0.6f;
    l.spot_exponent = 4.0f;
    assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_OK);
    kdrt_light_init(&l);
    l.type = KDRT_LIGHT_AREA;
    l.position[0] = 1.0f;
    l.position[1] = 2.0f;
    l.edge_u[0] = 0.5f;
    l.edge_v[2] = 0.5f;
    assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_OK);
    kdrt_light_init(&l);
    l.position[0] = -1.0f;
    l.position[1] = 2.0f;
    l.position[2] = 1.0f;
    assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_OK);
    kdrt_light_init(&l);
    l.type = KDRT_LIGHT_TRIANGLES;
    l.material = em;
    assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_OK);
    t = build(s);
    packets_match_single(t, c, "glass slab, spot + area + point + emissive lights");
    kdrt_tree_release(t);
    kdrt_camera_release(c);
    const char *shared[] = {"cornell-box/CornellBox-Original.obj", "cornell-box/CornellBox-Water.obj"};
    for (int i = 0; i < 2; i++) {
        char buf[4096];
        const char *path = kdrt_test_scene_path(shared[i], buf, sizeof buf);
        if (!path) continue;
        kdrt_scene *sc = NULL;
        assert_int_equal(kdrt_scene_load(path, NULL, &sc), KDRT_OK);
        t = build(sc);
        kdrt_camera *fc = camera(0, 0, 1, 0, 0, 0, 45.0f, 80, 60);
        assert_int_equal(kdrt_camera_fit_scene(fc, kdrt_tree_scene(t)), KDRT_OK);
        packets_match_single(t, fc, shared[i]);
        kdrt_camera_release(fc);
        kdrt_tree_release(t);
    }
}

static float *read_pfm(const char *path, uint32_t *w, uint32_t *h)
{
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    char tag[3] = {0};
    float scale;
    float *img = NULL;
    if (fscanf(f, "%2s %u %u %f", tag, w, h, &scale) == 4 && !strcmp(tag, "PF") && scale < 0 && fgetc(f) == '\n') {
        size_t n = (size_t)*w * *h * 3;
        img = malloc(n * sizeof(float));
        for (uint32_t y = *h; y-- > 0;)
            if (fread(img + 3 * (size_t)y * *w, sizeof(float), 3 * (size_t)*w, f) != 3 * (size_t)*w) {
                free(img);
                img = NULL;
                break;
            }
    }
    fclose(f);
    return img;
}

static void golden(const char *scene_name, const char *golden_name, int aa)
{
    char buf[4096], gbuf[4096];
    const char *path = kdrt_test_scene_path(scene_name, buf, sizeof buf);
    if (!path) {
        skip();
        return;
    }
    kdrt_scene *s = NULL;
    assert_int_equal(kdrt_scene_load(path, NULL, &s), KDRT_OK);
    const float e[3] = {0.3f, 0.6f, 1.0f}, a[3] = {0, 0, 0}, u[3] = {0, 1, 0};
    kdrt_camera *c = NULL;
    assert_int_equal(kdrt_camera_create(e, a, u, 45, 48, 48, &c), KDRT_OK);
    assert_int_equal(kdrt_camera_fit_scene(c, s), KDRT_OK);
    kdrt_tree *t = build(s);
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    o.aa_mode = aa;
    o.area_light_samples = 4;
    float *img = render(t, c, &o, NULL);
    kdrt_test_source_path(golden_name, gbuf, sizeof gbuf);
    if (getenv("KDRT_UPDATE_GOLDEN")) {
        assert_int_equal(kdrt_image_write(gbuf, img, 48, 48, KDRT_IMAGE_PFM), KDRT_OK);
        print_message("wrote %s\n", gbuf);
    }
    uint32_t w = 0, h = 0;
    float *ref = read_pfm(gbuf, &w, &h);
    assert_non_null(ref);
    assert_true(w == 48 && h == 48);
    /* Tolerance: the reference came from this renderer; allow rounding-level drift (other
     * compilers, tree layouts that pick the other of two triangles on a shared edge) but no
     * visible change: 99% of values within 0.02, mean absolute difference below 0.003. */
    size_t n = 48 * 48 * 3, off = 0;
    double sum = 0;
    for (size_t i = 0; i < n; i++) {
        double d = fabs((double)img[i] - ref[i]);
        sum += d;
        if (d > 0.02) off++;
    }
    print_message("%s: mean |diff| %.2e, %zu of %zu values off by > 0.02\n", golden_name, sum / n, off, n);
    assert_true(off <= n / 100);
    assert_true(sum / n < 0.003);
    free(ref);
    free(img);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

static void test_golden_bunny(void **state)
{
    (void)state;
    golden("stanford-bunny.obj", "tests/golden/render/bunny_48.pfm", KDRT_AA_OFF);
}

static void test_golden_cornell_water(void **state)
{
    (void)state;
    golden("cornell-box/CornellBox-Water.obj", "tests/golden/render/cornell_water_48.pfm", KDRT_AA_ADAPTIVE);
}

/* ---------------------------------------------------------------------------------------- */
/* Images, options, errors                                                                   */

/* Radiance RGBE: a width under 8 is written flat (no run-length coding), so the pixels can be
 * read back directly: 4 bytes r, g, b, e per pixel, value = (byte + 0.5) * 2^(e - 136). */
static void test_image_write_hdr(const char *dir)
{
    const uint32_t w = 5, h = 3;
    float img[5 * 3 * 3];
    for (int i = 0; i < 45; i++) img[i] = 0.01f * (float)(i * i);   /* 0 .. 19.36 */
    img[4] = -1.0f;
    img[5] = NAN;
    img[6] = INFINITY;
    char path[512];
    snprintf(path, sizeof path, "%s/a.hdr", dir);
    assert_int_equal(kdrt_image_write(path, img, w, h, KDRT_IMAGE_AUTO), KDRT_OK);
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    char line[128];
    assert_non_null(fgets(line, sizeof line, f));
    assert_string_equal(line, "#?RADIANCE\n");
    bool format = false;
    while (fgets(line, sizeof line, f) && line[0] != '\n')
        if (!strcmp(line, "FORMAT=32-bit_rle_rgbe\n")) format = true;
    assert_true(format);
    unsigned fw, fh;
    assert_int_equal(fscanf(f, "-Y %u +X %u", &fh, &fw), 2);
    assert_true(fw == w && fh == h);
    assert_int_equal(fgetc(f), '\n');
    unsigned char px[5 * 3 * 4];
    assert_int_equal(fread(px, 1, sizeof px, f), sizeof px);
    assert_int_equal(fgetc(f), EOF);
    fclose(f);
    for (uint32_t p = 0; p < w * h; p++) {
        const unsigned char *q = px + 4 * p;
        float m = 0.0f;
        for (int k = 0; k < 3; k++) {
            float v = img[3 * p + k];
            m = v > m && v < 1e38f ? v : m;
        }
        if (p == 2) m = 1e38f;   /* the infinity, written as 1e38 */
        for (int k = 0; k < 3; k++) {
            float v = img[3 * p + k];
            float want = !(v > 0.0f) ? 0.0f : v < 1e38f ? v : 1e38f;
            float got = q[3] ? ldexpf((float)q[k] + 0.5f, q[3] - 136) : 0.0f;
            if (want == 0.0f) {
                /* 0 (and negatives, NaN) encode as byte 0: at most half a step of the shared exponent */
                assert_true(q[k] == 0);
            } else {
                assert_true(fabsf(got - want) <= m / 256.0f);
            }
        }
    }
    /* wider images are run-length coded; only check that they are written */
    float big[64 * 2 * 3];
    for (int i = 0; i < 64 * 2 * 3; i++) big[i] = 0.5f;
    assert_int_equal(kdrt_image_write(path, big, 64, 2, KDRT_IMAGE_HDR), KDRT_OK);
}

static void test_image_write(void **state)
{
    (void)state;
    const uint32_t w = 5, h = 3;
    float img[5 * 3 * 3];
    for (int i = 0; i < 45; i++) img[i] = (float)i / 30.0f - 0.2f;
    img[7] = NAN;
    char path[512];
    const char *dir = kdrt_test_tmpdir();
    snprintf(path, sizeof path, "%s/a.pfm", dir);
    assert_int_equal(kdrt_image_write(path, img, w, h, KDRT_IMAGE_AUTO), KDRT_OK);
    uint32_t rw, rh;
    float *back = read_pfm(path, &rw, &rh);
    assert_non_null(back);
    assert_true(rw == w && rh == h);
    assert_memory_equal(back, img, 7 * sizeof(float));
    free(back);
    snprintf(path, sizeof path, "%s/a.ppm", dir);
    assert_int_equal(kdrt_image_write(path, img, w, h, KDRT_IMAGE_AUTO), KDRT_OK);
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    char magic[3] = {0};
    unsigned fw, fh, mx;
    assert_int_equal(fscanf(f, "%2s %u %u %u", magic, &fw, &fh, &mx), 4);
    fgetc(f);
    unsigned char px[45];
    assert_int_equal(fread(px, 1, 45, f), 45);
    fclose(f);
    assert_string_equal(magic, "P6");
    assert_true(fw == w && fh == h && mx == 255);
    assert_int_equal(px[0], 0);          /* negative -> 0 */
    assert_int_equal(px[7], 0);          /* NaN -> 0 */
    assert_int_equal(px[44], 255);       /* > 1 -> 255 */
    /* 0.5 linear is 188 in sRGB. */
    float half[3] = {0.5f, 0.5f, 0.5f};
    assert_int_equal(kdrt_image_write(path, half, 1, 1, KDRT_IMAGE_PPM), KDRT_OK);
    f = fopen(path, "rb");
    assert_int_equal(fscanf(f, "%2s %u %u %u", magic, &fw, &fh, &mx), 4);
    fgetc(f);
    assert_int_equal(fread(px, 1, 3, f), 3);
    fclose(f);
    assert_int_equal(px[0], 188);
    test_image_write_hdr(dir);
    snprintf(path, sizeof path, "%s/a.png", dir);
    assert_int_equal(kdrt_image_write(path, img, w, h, KDRT_IMAGE_AUTO), KDRT_OK);
    f = fopen(path, "rb");
    unsigned char sig[8];
    assert_int_equal(fread(sig, 1, 8, f), 8);
    fclose(f);
    assert_memory_equal(sig, "\x89PNG\r\n\x1a\n", 8);

    snprintf(path, sizeof path, "%s/a.bmp", dir);
    assert_int_equal(kdrt_image_write(path, img, w, h, KDRT_IMAGE_AUTO), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_image_write(path, img, 0, h, KDRT_IMAGE_PNG), KDRT_ERR_INVALID_ARGUMENT);
    snprintf(path, sizeof path, "%s/no/such/dir/a.png", dir);
    assert_int_equal(kdrt_image_write(path, img, w, h, KDRT_IMAGE_AUTO), KDRT_ERR_IO);
    assert_non_null(strstr(kdrt_last_error(), "no/such/dir"));
}

/* The render progress callback: on the calling thread, fractions rising to 1 (the last call),
 * the same image and rays as without it; a nonzero return stops the render with
 * KDRT_ERR_CANCELLED; jobs refuse it. */
typedef struct progress_log {
    pthread_t caller;
    int calls, wrong_thread, stop_after;
    double last;
    bool rising;
} progress_log;

static int log_progress(void *user, double f)
{
    progress_log *l = user;
    l->wrong_thread += !pthread_equal(pthread_self(), l->caller);
    l->rising &= f > l->last && f <= 1.0;
    l->last = f;
    l->calls++;
    return l->stop_after > 0 && l->calls >= l->stop_after;
}

static void test_render_progress(void **state)
{
    (void)state;
    kdrt_tree *t = edge_scene();
    kdrt_camera *c = camera(0, 1, 3, 0, 0, 0, 50, 160, 120);
    const int aa[2] = {KDRT_AA_OFF, KDRT_AA_ADAPTIVE};
    for (int a = 0; a < 2; a++)
        for (int threads = 1; threads <= 3; threads += 2) {
            kdrt_render_options o;
            kdrt_render_options_init(&o);
            o.aa_mode = aa[a];
            o.threads = threads;
            o.tile_size = 8;   /* 300 tiles (and 336 corner tiles): many reports */
            kdrt_render_stats st0, st1;
            float *ref = render(t, c, &o, &st0);
            progress_log l = {pthread_self(), 0, 0, 0, 0.0, true};
            o.progress = log_progress;
            o.progress_user = &l;
            float *img = render(t, c, &o, &st1);
            assert_memory_equal(img, ref, 160 * 120 * 3 * sizeof(float));
            assert_true(st0.primary_rays == st1.primary_rays && st0.shadow_rays == st1.shadow_rays &&
                        st0.supersample_rays == st1.supersample_rays);
            assert_int_equal(l.wrong_thread, 0);
            assert_true(l.rising && l.last == 1.0);
            assert_true(l.calls >= 1 && l.calls <= 101);
            if (threads == 1) {
                /* thread 0 does every tile: a report about every 1 % */
                assert_true(l.calls >= 50);
                /* cancel at the third report (with more threads, thread 0 might report less
                 * than three times on a loaded machine) */
                progress_log k = {pthread_self(), 0, 0, 3, 0.0, true};
                o.progress_user = &k;
                kdrt_render_stats st2;
                assert_int_equal(kdrt_render(t, c, &o, img, &st2), KDRT_ERR_CANCELLED);
                assert_non_null(strstr(kdrt_last_error(), "progress"));
                assert_int_equal(k.calls, 3);
            }
            free(img);
            free(ref);
        }
    kdrt_job_options jo;
    kdrt_job_options_init(&jo);
    jo.render.progress = log_progress;
    kdrt_job *job = NULL;
    assert_int_equal(kdrt_job_start(t, c, &jo, NULL, NULL, &job), KDRT_ERR_INVALID_ARGUMENT);
    assert_null(job);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

static void test_options_and_errors(void **state)
{
    (void)state;
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    assert_int_equal(o.aa_max_depth, 2);
    assert_true(o.aa_threshold == 0.1f);
    assert_int_equal(sizeof(kdrt_render_options), 104);
    assert_int_equal(sizeof(kdrt_render_stats), 64);
    kdrt_tree *t = edge_scene();
    kdrt_camera *c = camera(0, 1, 3, 0, 0, 0, 50, 4, 4);
    float img[48];
    assert_int_equal(kdrt_render(NULL, c, &o, img, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_render(t, NULL, &o, img, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_render(t, c, &o, NULL, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_render(t, c, NULL, img, NULL), KDRT_OK);
    kdrt_render_options bad = o;
    bad.aa_mode = 9;
    assert_int_equal(kdrt_render(t, c, &bad, img, NULL), KDRT_ERR_INVALID_ARGUMENT);
    bad = o;
    bad.schedule = -1;
    assert_int_equal(kdrt_render(t, c, &bad, img, NULL), KDRT_ERR_INVALID_ARGUMENT);
    bad = o;
    bad.tile_size = 0;
    assert_int_equal(kdrt_render(t, c, &bad, img, NULL), KDRT_ERR_INVALID_ARGUMENT);
    bad = o;
    bad.min_contribution = NAN;
    assert_int_equal(kdrt_render(t, c, &bad, img, NULL), KDRT_ERR_INVALID_ARGUMENT);
    bad = o;
    bad.reserved = 1;
    assert_int_equal(kdrt_render(t, c, &bad, img, NULL), KDRT_ERR_INVALID_ARGUMENT);
    /* max_depth 0 traces no secondary rays; the threshold cuts paths too. */
    kdrt_render_stats st;
    o.max_depth = 0;
    assert_int_equal(kdrt_render(t, c, &o, img, &st), KDRT_OK);
    assert_true(st.reflection_rays == 0 && st.refraction_rays == 0);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_phong_plane),
        cmocka_unit_test(test_spot_plane),
        cmocka_unit_test(test_min_contribution),
        cmocka_unit_test(test_default_material),
        cmocka_unit_test(test_falloff_terms),
        cmocka_unit_test(test_shadow_ambient_only),
        cmocka_unit_test(test_no_self_shadowing_far_away),
        cmocka_unit_test(test_vertex_normals),
        cmocka_unit_test(test_mirror),
        cmocka_unit_test(test_refraction_slab),
        cmocka_unit_test(test_nested_media),
        cmocka_unit_test(test_overlapping_media),
        cmocka_unit_test(test_total_internal_reflection),
        cmocka_unit_test(test_determinism_threads_schedules),
        cmocka_unit_test(test_tiles_match_full_frame),
        cmocka_unit_test(test_adaptive_supersampling),
        cmocka_unit_test(test_area_and_emissive_lights),
        cmocka_unit_test(test_emitters_with_lights),
        cmocka_unit_test(test_packets_match_single_rays),
        cmocka_unit_test(test_golden_bunny),
        cmocka_unit_test(test_golden_cornell_water),
        cmocka_unit_test(test_image_write),
        cmocka_unit_test(test_render_progress),
        cmocka_unit_test(test_options_and_errors),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
