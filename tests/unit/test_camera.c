/* test_camera.c - the pinhole camera: parameters, rays, navigation, fit. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include <math.h>
#include <string.h>

#include "kdrt.h"
#include "camera/camera.h"

static const float EYE[3] = {1, 2, 5}, AT[3] = {0, 0.5f, 0}, UP[3] = {0, 1, 0};

static kdrt_camera *make(void)
{
    kdrt_camera *c = NULL;
    assert_int_equal(kdrt_camera_create(EYE, AT, UP, 60.0f, 320, 200, &c), KDRT_OK);
    assert_non_null(c);
    return c;
}

static double dist(const float a[3], const float b[3])
{
    double s = 0;
    for (int i = 0; i < 3; i++) s += ((double)a[i] - b[i]) * ((double)a[i] - b[i]);
    return sqrt(s);
}

static void unit(const float a[3], const float b[3], double o[3])
{
    double l = dist(a, b);
    for (int i = 0; i < 3; i++) o[i] = ((double)b[i] - a[i]) / l;
}

static double dotd(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static void test_create_and_get(void **state)
{
    (void)state;
    kdrt_camera *c = make();
    float e[3], a[3], u[3], fov;
    uint32_t w, h;
    assert_int_equal(kdrt_camera_get_view(c, e, a, u), KDRT_OK);
    assert_memory_equal(e, EYE, sizeof e);
    assert_memory_equal(a, AT, sizeof a);
    assert_memory_equal(u, UP, sizeof u);
    assert_int_equal(kdrt_camera_get_lens(c, &fov, &w, &h), KDRT_OK);
    assert_true(fov == 60.0f && w == 320 && h == 200);
    assert_int_equal(kdrt_camera_set_fov(c, 30.0f), KDRT_OK);
    assert_int_equal(kdrt_camera_set_size(c, 64, 48), KDRT_OK);
    assert_int_equal(kdrt_camera_get_lens(c, &fov, &w, &h), KDRT_OK);
    assert_true(fov == 30.0f && w == 64 && h == 48);
    kdrt_camera_retain(c);
    kdrt_camera_release(c);
    kdrt_camera_release(c);
    kdrt_camera_release(NULL);
}

static void test_invalid(void **state)
{
    (void)state;
    kdrt_camera *c = (kdrt_camera *)&c;
    const float nan3[3] = {NAN, 0, 0}, inf3[3] = {0, INFINITY, 0};
    assert_int_equal(kdrt_camera_create(nan3, AT, UP, 60, 10, 10, &c), KDRT_ERR_INVALID_ARGUMENT);
    assert_null(c);
    assert_int_equal(kdrt_camera_create(EYE, inf3, UP, 60, 10, 10, &c), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_create(EYE, AT, nan3, 60, 10, 10, &c), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_create(EYE, AT, UP, 60, 0, 10, &c), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_create(EYE, AT, UP, 60, 10, 0, &c), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_create(EYE, AT, UP, 0, 10, 10, &c), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_create(EYE, AT, UP, 180, 10, 10, &c), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_create(EYE, AT, UP, -5, 10, 10, &c), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_create(EYE, AT, UP, NAN, 10, 10, &c), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_create(EYE, EYE, UP, 60, 10, 10, &c), KDRT_ERR_INVALID_ARGUMENT);
    /* up parallel to the view direction (looking straight down) */
    const float above[3] = {0, 10, 0}, origin[3] = {0, 0, 0}, zero[3] = {0, 0, 0};
    assert_int_equal(kdrt_camera_create(above, origin, UP, 60, 10, 10, &c), KDRT_ERR_INVALID_ARGUMENT);
    assert_true(strstr(kdrt_last_error(), "parallel") != NULL);
    assert_int_equal(kdrt_camera_create(EYE, AT, zero, 60, 10, 10, &c), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_create(NULL, AT, UP, 60, 10, 10, &c), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_create(EYE, AT, UP, 60, 10, 10, NULL), KDRT_ERR_INVALID_ARGUMENT);

    /* Failing setters leave the camera unchanged. */
    c = make();
    assert_int_equal(kdrt_camera_set_fov(c, 200), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_set_size(c, 0, 5), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_set_view(c, above, origin, UP), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_zoom(c, 0.0f), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_zoom(c, NAN), KDRT_ERR_INVALID_ARGUMENT);
    /* zooming out by 1e38 overflows the eye position: refused as such, not as a bad up vector */
    assert_int_equal(kdrt_camera_zoom(c, 1e-38f), KDRT_ERR_INVALID_ARGUMENT);
    assert_null(strstr(kdrt_last_error(), "parallel"));
    assert_int_equal(kdrt_camera_tilt(c, KDRT_DIRECTION_UP, NAN), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_tilt(c, (kdrt_direction)7, 1.0f), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_orbit(c, nan3, KDRT_DIRECTION_UP, 1.0f), KDRT_ERR_INVALID_ARGUMENT);
    const float lo[3] = {1, 1, 1}, hi[3] = {0, 2, 2};
    assert_int_equal(kdrt_camera_fit(c, lo, hi), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_ray r;
    assert_int_equal(kdrt_camera_ray(c, NAN, 0, &r), KDRT_ERR_INVALID_ARGUMENT);
    float e[3], a[3], fov;
    uint32_t w, h;
    kdrt_camera_get_view(c, e, a, NULL);
    kdrt_camera_get_lens(c, &fov, &w, &h);
    assert_memory_equal(e, EYE, sizeof e);
    assert_memory_equal(a, AT, sizeof a);
    assert_true(fov == 60.0f && w == 320 && h == 200);
    kdrt_camera_release(c);
}

static void test_rays(void **state)
{
    (void)state;
    kdrt_camera *c = make();
    kdrt_ray r;
    double f[3];
    unit(EYE, AT, f);
    /* The image centre looks at the look-at point. */
    assert_int_equal(kdrt_camera_ray(c, 160.0f, 100.0f, &r), KDRT_OK);
    assert_memory_equal(r.org, EYE, sizeof r.org);
    double d[3] = {r.dir[0], r.dir[1], r.dir[2]};
    assert_true(fabs(dotd(d, d) - 1.0) < 1e-6);
    assert_true(dotd(d, f) > 1.0 - 1e-6);
    assert_true(r.tnear == 0.0f && isinf(r.tfar));
    /* The middle of the top edge is fov/2 above the view direction, towards up. */
    assert_int_equal(kdrt_camera_ray(c, 160.0f, 0.0f, &r), KDRT_OK);
    double t[3] = {r.dir[0], r.dir[1], r.dir[2]};
    assert_true(fabs(acos(dotd(t, f)) * 180.0 / M_PI - 30.0) < 1e-3);
    assert_true(t[1] > d[1]);
    /* The left edge: horizontal half angle atan(tan(30) * 320/200). */
    assert_int_equal(kdrt_camera_ray(c, 0.0f, 100.0f, &r), KDRT_OK);
    double l[3] = {r.dir[0], r.dir[1], r.dir[2]};
    double expect = atan(tan(M_PI / 6) * 1.6) * 180.0 / M_PI;
    assert_true(fabs(acos(dotd(l, f)) * 180.0 / M_PI - expect) < 1e-3);
    kdrt_camera_release(c);
}

static void test_tilt(void **state)
{
    (void)state;
    kdrt_camera *c = make();
    float e[3], a[3], u[3];
    double f0[3], f1[3];
    unit(EYE, AT, f0);
    double d0 = dist(EYE, AT);
    assert_int_equal(kdrt_camera_tilt(c, KDRT_DIRECTION_LEFT, 90.0f), KDRT_OK);
    kdrt_camera_get_view(c, e, a, u);
    assert_memory_equal(e, EYE, sizeof e);           /* the eye stays put */
    assert_true(fabs(dist(e, a) - d0) < 1e-4 * d0);
    unit(e, a, f1);
    /* turned by 90 degrees about up (y): the height is kept, the horizontal part turned */
    assert_true(fabs(f1[1] - f0[1]) < 1e-5);
    assert_true(fabs(f0[0] * f1[0] + f0[2] * f1[2]) < 1e-5);
    /* Turning left from looking along -z (roughly) goes towards -x. */
    assert_true(f1[0] < 0.0);
    assert_int_equal(kdrt_camera_tilt(c, KDRT_DIRECTION_RIGHT, 90.0f), KDRT_OK);
    assert_int_equal(kdrt_camera_tilt(c, KDRT_DIRECTION_UP, 25.0f), KDRT_OK);
    kdrt_camera_get_view(c, e, a, u);
    assert_memory_equal(e, EYE, sizeof e);
    unit(e, a, f1);
    assert_true(f1[1] > f0[1]);                       /* looks higher */
    assert_true(fabs(acos(fmin(1.0, dotd(f0, f1))) * 180 / M_PI - 25.0) < 1e-3);
    /* Tilting far up never degenerates (up turns with the view), and tilts undo exactly. */
    assert_int_equal(kdrt_camera_tilt(c, KDRT_DIRECTION_UP, 80.0f), KDRT_OK);
    assert_int_equal(kdrt_camera_tilt(c, KDRT_DIRECTION_DOWN, 105.0f), KDRT_OK);
    kdrt_camera_get_view(c, e, a, u);
    unit(e, a, f1);
    assert_true(dotd(f0, f1) > 1.0 - 1e-6);
    kdrt_camera_release(c);
}

/* A huge up vector is as good as a unit one: the same views after orbiting and tilting. */
static void test_huge_up(void **state)
{
    (void)state;
    const float eye[3] = {0, 0, 5}, at[3] = {0, 0, 0}, up1[3] = {0, 1, 0}, upbig[3] = {0, 1e30f, 0};
    kdrt_camera *a = NULL, *b = NULL;
    assert_int_equal(kdrt_camera_create(eye, at, up1, 45, 8, 8, &a), KDRT_OK);
    assert_int_equal(kdrt_camera_create(eye, at, upbig, 45, 8, 8, &b), KDRT_OK);
    assert_int_equal(kdrt_camera_orbit(a, NULL, KDRT_DIRECTION_RIGHT, 90.0f), KDRT_OK);
    assert_int_equal(kdrt_camera_orbit(b, NULL, KDRT_DIRECTION_RIGHT, 90.0f), KDRT_OK);
    assert_int_equal(kdrt_camera_tilt(a, KDRT_DIRECTION_LEFT, 20.0f), KDRT_OK);
    assert_int_equal(kdrt_camera_tilt(b, KDRT_DIRECTION_LEFT, 20.0f), KDRT_OK);
    float ea[3], la[3], ua[3], eb[3], lb[3], ub[3];
    kdrt_camera_get_view(a, ea, la, ua);
    kdrt_camera_get_view(b, eb, lb, ub);
    assert_true(dist(ea, eb) < 1e-5 && dist(la, lb) < 1e-5);
    assert_true(fabs(ea[0]) > 4.9);   /* the orbit went a quarter turn round */
    kdrt_camera_release(a);
    kdrt_camera_release(b);
}

static void test_orbit_zoom(void **state)
{
    (void)state;
    kdrt_camera *c = make();
    float e[3], a[3], u[3];
    double r0 = dist(EYE, AT);
    for (int i = 0; i < 12; i++) {
        kdrt_direction d = (kdrt_direction)(i % 4);
        assert_int_equal(kdrt_camera_orbit(c, NULL, d, 17.0f + (float)i), KDRT_OK);
        kdrt_camera_get_view(c, e, a, u);
        assert_true(fabs(dist(e, AT) - r0) < 1e-4 * r0);  /* distance to the centre kept */
        assert_true(dist(a, AT) < 1e-4);                  /* still looking at the centre */
    }
    kdrt_camera_release(c);

    c = make();
    assert_int_equal(kdrt_camera_orbit(c, NULL, KDRT_DIRECTION_LEFT, 90.0f), KDRT_OK);
    kdrt_camera_get_view(c, e, a, u);
    /* Eye at (1,2,5) relative (1,1.5,5) around y: moving left (-right = -x at start) by 90. */
    assert_true(e[0] < EYE[0]);
    assert_true(fabs(e[1] - EYE[1]) < 1e-5);
    kdrt_camera_release(c);

    c = make();
    const float centre[3] = {3, 0, 0};
    double rc = dist(EYE, centre);
    assert_int_equal(kdrt_camera_orbit(c, centre, KDRT_DIRECTION_UP, 30.0f), KDRT_OK);
    kdrt_camera_get_view(c, e, a, u);
    assert_true(fabs(dist(e, centre) - rc) < 1e-4 * rc);
    assert_true(fabs(dist(a, centre) - dist(AT, centre)) < 1e-4);
    assert_true(fabs(dist(e, a) - r0) < 1e-4 * r0);
    kdrt_camera_release(c);

    c = make();
    assert_int_equal(kdrt_camera_zoom(c, 2.0f), KDRT_OK);
    kdrt_camera_get_view(c, e, a, u);
    assert_true(fabs(dist(e, a) - r0 / 2) < 1e-5 * r0);
    double f0[3], f1[3];
    unit(EYE, AT, f0);
    unit(e, a, f1);
    assert_true(dotd(f0, f1) > 1.0 - 1e-6);
    assert_int_equal(kdrt_camera_zoom(c, 0.25f), KDRT_OK);
    kdrt_camera_get_view(c, e, a, u);
    assert_true(fabs(dist(e, a) - r0 * 2) < 1e-5 * r0);
    kdrt_camera_release(c);
}

/* Project p into normalised image coordinates of the camera (|x|, |y| <= 1 inside). */
static void project(const kdrt_camera *c, const float p[3], double *x, double *y, double *z)
{
    float e[3], a[3], u[3], fov;
    uint32_t w, h;
    kdrt_camera_get_view(c, e, a, u);
    kdrt_camera_get_lens(c, &fov, &w, &h);
    double f[3], r[3], up[3], uu[3] = {u[0], u[1], u[2]};
    unit(e, a, f);
    r[0] = f[1] * uu[2] - f[2] * uu[1];
    r[1] = f[2] * uu[0] - f[0] * uu[2];
    r[2] = f[0] * uu[1] - f[1] * uu[0];
    double rl = sqrt(dotd(r, r));
    for (int i = 0; i < 3; i++) r[i] /= rl;
    up[0] = r[1] * f[2] - r[2] * f[1];
    up[1] = r[2] * f[0] - r[0] * f[2];
    up[2] = r[0] * f[1] - r[1] * f[0];
    double v[3] = {p[0] - (double)e[0], p[1] - (double)e[1], p[2] - (double)e[2]};
    double th = tan(fov * M_PI / 360.0);
    *z = dotd(v, f);
    *x = dotd(v, r) / *z / (th * w / h);
    *y = dotd(v, up) / *z / th;
}

static void test_fit(void **state)
{
    (void)state;
    const float lo[3] = {-3, 10, 2}, hi[3] = {5, 11, 9};
    for (int k = 0; k < 2; k++) {
        kdrt_camera *c = make();
        if (k) assert_int_equal(kdrt_camera_set_size(c, 100, 400), KDRT_OK); /* portrait */
        assert_int_equal(kdrt_camera_fit(c, lo, hi), KDRT_OK);
        double maxabs = 0;
        for (int i = 0; i < 8; i++) {
            float p[3] = {(i & 1) ? hi[0] : lo[0], (i & 2) ? hi[1] : lo[1], (i & 4) ? hi[2] : lo[2]};
            double x, y, z;
            project(c, p, &x, &y, &z);
            assert_true(z > 0);
            assert_true(fabs(x) <= 1.0 && fabs(y) <= 1.0);
            maxabs = fmax(maxabs, fmax(fabs(x), fabs(y)));
        }
        assert_true(maxabs > 0.3);   /* not absurdly far away */
        float e[3], a[3];
        kdrt_camera_get_view(c, e, a, NULL);
        for (int i = 0; i < 3; i++) assert_true(fabs(a[i] - 0.5 * (lo[i] + hi[i])) < 1e-5);
        kdrt_camera_release(c);
    }
    /* A single point still gives a valid camera. */
    kdrt_camera *c = make();
    assert_int_equal(kdrt_camera_fit(c, lo, lo), KDRT_OK);
    kdrt_camera_release(c);
}

static void test_fit_scene(void **state)
{
    (void)state;
    kdrt_scene *s = NULL;
    assert_int_equal(kdrt_scene_create(&s), KDRT_OK);
    kdrt_camera *c = make();
    assert_int_equal(kdrt_camera_fit_scene(c, s), KDRT_ERR_INVALID_ARGUMENT);  /* empty */
    const float pos[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    const uint32_t idx[3] = {0, 1, 2};
    assert_int_equal(kdrt_scene_add_mesh(s, pos, 3, idx, 1, NULL, NULL, KDRT_INVALID_ID, NULL), KDRT_OK);
    assert_int_equal(kdrt_camera_fit_scene(c, s), KDRT_OK);
    float a[3];
    kdrt_camera_get_view(c, NULL, a, NULL);
    assert_true(fabs(a[0] - 0.5) < 1e-6 && fabs(a[1] - 0.5) < 1e-6 && fabs(a[2]) < 1e-6);
    kdrt_camera_release(c);
    kdrt_scene_release(s);
}

/* kdrt__camera_rays (four rays at a time in SSE lanes) gives every ray bit for bit what
 * kdrt__camera_ray gives it, and writes only the rays of its lane mask: pixel centres, corners,
 * points outside the image, a far-off eye, masks with holes, n = 4 and 16. */
static void test_rays_batch(void **state)
{
    (void)state;
    const float eyes[2][3] = {{1, 2, 5}, {3e7f, -2e7f, 1e7f}};
    const uint32_t sizes[2][2] = {{320, 200}, {7, 3}};
    uint32_t seed = 12345;
    for (int e = 0; e < 2; e++)
        for (int sz = 0; sz < 2; sz++) {
            kdrt_camera *c = NULL;
            assert_int_equal(kdrt_camera_create(eyes[e], AT, UP, e ? 10.0f : 60.0f, sizes[sz][0], sizes[sz][1], &c),
                             KDRT_OK);
            for (int round = 0; round < 200; round++) {
                const int n = round & 1 ? 16 : 4;
                float x[16], y[16];
                for (int i = 0; i < 16; i++) {
                    seed = seed * 1664525u + 1013904223u;
                    const float u = (float)(seed >> 8) / 16777216.0f;   /* [0, 1) */
                    seed = seed * 1664525u + 1013904223u;
                    const float v = (float)(seed >> 8) / 16777216.0f;
                    switch ((round + i) % 4) {
                    case 0: x[i] = (float)(seed % sizes[sz][0]) + 0.5f; y[i] = (float)(seed % sizes[sz][1]) + 0.5f; break;
                    case 1: x[i] = u * (float)sizes[sz][0]; y[i] = v * (float)sizes[sz][1]; break;
                    case 2: x[i] = (u - 0.5f) * 1e4f; y[i] = (v - 0.5f) * 1e4f; break;   /* far outside */
                    default: x[i] = (float)(i & 1) * (float)sizes[sz][0]; y[i] = (float)(i >> 1 & 1) * (float)sizes[sz][1];
                    }
                }
                seed = seed * 1664525u + 1013904223u;
                const int lanes = (int)((seed >> 7) & ((1u << n) - 1u));
                kdrt_ray got[16], want[16];
                memset(got, 0x5a, sizeof got);
                memset(want, 0x5a, sizeof want);
                kdrt__camera_rays(c, n, x, y, lanes, got);
                for (int i = 0; i < n; i++)
                    if ((lanes >> i) & 1) kdrt__camera_ray(c, x[i], y[i], &want[i]);
                assert_memory_equal(got, want, sizeof got);
            }
            kdrt_camera_release(c);
        }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_create_and_get), cmocka_unit_test(test_invalid),
        cmocka_unit_test(test_rays),           cmocka_unit_test(test_tilt),
        cmocka_unit_test(test_orbit_zoom),
        cmocka_unit_test(test_huge_up),     cmocka_unit_test(test_fit),
        cmocka_unit_test(test_fit_scene),   cmocka_unit_test(test_rays_batch),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
