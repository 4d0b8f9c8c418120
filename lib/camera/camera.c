/* camera.c - the pinhole camera and the original program's navigation (tilt, zoom, orbit, fit). */
#include "camera/camera.h"
#include "scene/scene.h"

#include <stddef.h>
#include <stdlib.h>
#include <string.h>
#if defined(__SSE2__)
#  include <emmintrin.h>
#endif

#define KDRT__CAMERA_MAX_SIZE 65536u
#define KDRT__PI 3.14159265358979323846

/* Normalise a finite vector whose squared length may overflow or underflow (an eye 1e30 away):
 * scaled by its largest component first. false for the zero vector. */
static bool normalize_scaled(float a[3])
{
    float m = fmaxf(fabsf(a[0]), fmaxf(fabsf(a[1]), fabsf(a[2])));
    if (!(m > 0.0f)) return false;
    kdrt__v3_scale(a, a, 1.0f / m);
    if (!kdrt__v3_finite(a)) return false;   /* m subnormal: 1/m overflowed */
    return kdrt__v3_normalize(a) > 0.0f;
}

kdrt_status kdrt__camera_configure(kdrt_camera *cam, const float eye[3], const float look_at[3],
                                   const float up[3], float fov_degrees, uint32_t width,
                                   uint32_t height)
{
    if (!kdrt__v3_finite(eye) || !kdrt__v3_finite(look_at) || !kdrt__v3_finite(up))
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "camera: eye, look_at and up must be finite");
    if (!(fov_degrees > 0.0f && fov_degrees < 180.0f))
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "camera: field of view %g not in (0, 180) degrees",
                          (double)fov_degrees);
    if (width == 0 || height == 0 || width > KDRT__CAMERA_MAX_SIZE || height > KDRT__CAMERA_MAX_SIZE)
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "camera: image size %ux%u not in [1, %u]", width,
                          height, KDRT__CAMERA_MAX_SIZE);
    float f[3], r[3], u[3], upn[3];
    kdrt__v3_sub(f, look_at, eye);
    if (!kdrt__v3_finite(f))
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "camera: eye and look_at too far apart (overflow)");
    if (!normalize_scaled(f)) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "camera: eye and look_at coincide");
    kdrt__v3_copy(upn, up);
    if (!normalize_scaled(upn)) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "camera: up vector is zero");
    kdrt__v3_cross(r, f, upn);
    /* sin of the angle between view and up; below ~0.0006 degrees the basis is meaningless. */
    if (!(kdrt__v3_normalize(r) > 1e-5f))
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "camera: up vector parallel to the view direction");
    kdrt__v3_cross(u, r, f);

    kdrt__v3_copy(cam->eye, eye);
    kdrt__v3_copy(cam->look_at, look_at);
    kdrt__v3_copy(cam->up, up);
    cam->fov_degrees = fov_degrees;
    cam->width = width;
    cam->height = height;
    kdrt__v3_copy(cam->forward, f);
    kdrt__v3_copy(cam->right, r);
    kdrt__v3_copy(cam->up_ortho, u);

    /* Image plane at distance 1: half height tan(fov/2), half width that times the aspect. */
    double th = tan(0.5 * (double)fov_degrees * KDRT__PI / 180.0);
    float half_h = (float)th, half_w = (float)(th * (double)width / (double)height);
    for (int i = 0; i < 3; i++) {
        cam->corner[i] = f[i] - half_w * r[i] + half_h * u[i];
        cam->du[i] = r[i] * (2.0f * half_w / (float)width);
        cam->dv[i] = -u[i] * (2.0f * half_h / (float)height);
    }
    return KDRT_OK;
}

kdrt_status kdrt_camera_create(const float eye[3], const float look_at[3], const float up[3],
                               float fov_degrees, uint32_t width, uint32_t height, kdrt_camera **out)
{
    if (out) *out = NULL;
    if (!eye || !look_at || !up || !out)
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_create: NULL argument");
    kdrt_camera *cam = calloc(1, sizeof *cam);
    if (!cam) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory allocating a camera");
    kdrt_status s = kdrt__camera_configure(cam, eye, look_at, up, fov_degrees, width, height);
    if (s != KDRT_OK) {
        free(cam);
        return s;
    }
    kdrt__ref_init(&cam->refs);
    kdrt__clear_error();
    *out = cam;
    return KDRT_OK;
}

void kdrt_camera_retain(kdrt_camera *camera)
{
    if (camera) kdrt__ref_inc(&camera->refs);
}

void kdrt_camera_release(kdrt_camera *camera)
{
    if (camera && kdrt__ref_dec(&camera->refs)) free(camera);
}

kdrt_status kdrt_camera_set_view(kdrt_camera *camera, const float eye[3], const float look_at[3],
                                 const float up[3])
{
    if (!camera || !eye || !look_at || !up)
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_set_view: NULL argument");
    return kdrt__camera_configure(camera, eye, look_at, up, camera->fov_degrees, camera->width,
                                  camera->height);
}

kdrt_status kdrt_camera_set_fov(kdrt_camera *camera, float fov_degrees)
{
    if (!camera) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_set_fov: NULL camera");
    return kdrt__camera_configure(camera, camera->eye, camera->look_at, camera->up, fov_degrees,
                                  camera->width, camera->height);
}

kdrt_status kdrt_camera_set_size(kdrt_camera *camera, uint32_t width, uint32_t height)
{
    if (!camera) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_set_size: NULL camera");
    return kdrt__camera_configure(camera, camera->eye, camera->look_at, camera->up,
                                  camera->fov_degrees, width, height);
}

kdrt_status kdrt_camera_get_view(const kdrt_camera *camera, float eye[3], float look_at[3], float up[3])
{
    if (!camera) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_get_view: NULL camera");
    if (eye) kdrt__v3_copy(eye, camera->eye);
    if (look_at) kdrt__v3_copy(look_at, camera->look_at);
    if (up) kdrt__v3_copy(up, camera->up);
    return KDRT_OK;
}

kdrt_status kdrt_camera_get_lens(const kdrt_camera *camera, float *fov_degrees, uint32_t *width,
                                 uint32_t *height)
{
    if (!camera) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_get_lens: NULL camera");
    if (fov_degrees) *fov_degrees = camera->fov_degrees;
    if (width) *width = camera->width;
    if (height) *height = camera->height;
    return KDRT_OK;
}

/* Rodrigues' rotation of v about the unit axis k by angle a (radians), in double precision so
 * that a rotation and its inverse cancel to within float rounding. */
static void rotate(float out[3], const float v[3], const float k[3], double a)
{
    double c = cos(a), s = sin(a);
    double kv = (double)k[0] * v[0] + (double)k[1] * v[1] + (double)k[2] * v[2];
    double cx = (double)k[1] * v[2] - (double)k[2] * v[1];
    double cy = (double)k[2] * v[0] - (double)k[0] * v[2];
    double cz = (double)k[0] * v[1] - (double)k[1] * v[0];
    double r[3] = {v[0] * c + cx * s + k[0] * kv * (1 - c), v[1] * c + cy * s + k[1] * kv * (1 - c),
                   v[2] * c + cz * s + k[2] * kv * (1 - c)};
    out[0] = (float)r[0];
    out[1] = (float)r[1];
    out[2] = (float)r[2];
}

/* The axis and signed angle of a navigation step: LEFT/RIGHT about up, UP/DOWN about right.
 * `sign` flips the sense (tilt turns the view, orbit moves the camera, which are opposite). */
static kdrt_status nav_axis(const kdrt_camera *cam, kdrt_direction dir, float degrees, double sign,
                            float axis[3], double *angle, bool *vertical, const char *what)
{
    if (!isfinite(degrees)) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "%s: angle is not finite", what);
    double a = (double)degrees * KDRT__PI / 180.0;
    switch (dir) {
    case KDRT_DIRECTION_LEFT: a = a * sign; break;
    case KDRT_DIRECTION_RIGHT: a = -a * sign; break;
    case KDRT_DIRECTION_UP: a = a * sign; break;
    case KDRT_DIRECTION_DOWN: a = -a * sign; break;
    default: return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "%s: unknown direction %d", what, (int)dir);
    }
    *vertical = dir == KDRT_DIRECTION_UP || dir == KDRT_DIRECTION_DOWN;
    if (*vertical) {
        kdrt__v3_copy(axis, cam->right);
    } else {
        kdrt__v3_copy(axis, cam->up);
        normalize_scaled(axis);   /* up (0, 1e30, 0) is valid; its squared length is not */
    }
    *angle = a;
    return KDRT_OK;
}

kdrt_status kdrt_camera_tilt(kdrt_camera *camera, kdrt_direction direction, float degrees)
{
    if (!camera) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_tilt: NULL camera");
    float axis[3], v[3], up[3], look[3];
    double a = 0.0;
    bool vertical = false;
    /* Positive rotation about up turns forward towards -right (left); about right it turns
     * forward towards up. */
    kdrt_status s = nav_axis(camera, direction, degrees, 1.0, axis, &a, &vertical, "kdrt_camera_tilt");
    if (s != KDRT_OK) return s;
    kdrt__v3_sub(v, camera->look_at, camera->eye);
    rotate(v, v, axis, a);
    kdrt__v3_add(look, camera->eye, v);
    if (vertical) rotate(up, camera->up_ortho, axis, a);
    else kdrt__v3_copy(up, camera->up);
    return kdrt__camera_configure(camera, camera->eye, look, up, camera->fov_degrees, camera->width,
                                  camera->height);
}

kdrt_status kdrt_camera_zoom(kdrt_camera *camera, float factor)
{
    if (!camera) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_zoom: NULL camera");
    if (!(factor > 0.0f) || !isfinite(factor))
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_zoom: factor %g must be finite and > 0",
                          (double)factor);
    float v[3], eye[3];
    kdrt__v3_sub(v, camera->eye, camera->look_at);
    kdrt__v3_madd(eye, camera->look_at, 1.0f / factor, v);
    return kdrt__camera_configure(camera, eye, camera->look_at, camera->up, camera->fov_degrees,
                                  camera->width, camera->height);
}

kdrt_status kdrt_camera_orbit(kdrt_camera *camera, const float centre[3], kdrt_direction direction,
                              float degrees)
{
    if (!camera) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_orbit: NULL camera");
    float c[3];
    if (centre) {
        if (!kdrt__v3_finite(centre))
            return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_orbit: centre is not finite");
        kdrt__v3_copy(c, centre);
    } else {
        kdrt__v3_copy(c, camera->look_at);
    }
    float axis[3], e[3], l[3], up[3];
    double a = 0.0;
    bool vertical = false;
    /* Moving the camera left around the centre is a rotation of the eye towards -right, i.e. a
     * negative rotation about up (the opposite sense of a tilt); moving up is a negative
     * rotation about right, too. */
    kdrt_status s = nav_axis(camera, direction, degrees, -1.0, axis, &a, &vertical, "kdrt_camera_orbit");
    if (s != KDRT_OK) return s;
    kdrt__v3_sub(e, camera->eye, c);
    kdrt__v3_sub(l, camera->look_at, c);
    rotate(e, e, axis, a);
    rotate(l, l, axis, a);
    kdrt__v3_add(e, e, c);
    kdrt__v3_add(l, l, c);
    if (vertical) rotate(up, camera->up_ortho, axis, a);
    else kdrt__v3_copy(up, camera->up);
    return kdrt__camera_configure(camera, e, l, up, camera->fov_degrees, camera->width, camera->height);
}

kdrt_status kdrt_camera_fit(kdrt_camera *camera, const float bounds_min[3], const float bounds_max[3])
{
    if (!camera || !bounds_min || !bounds_max)
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_fit: NULL argument");
    if (!kdrt__v3_finite(bounds_min) || !kdrt__v3_finite(bounds_max))
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_fit: bounds are not finite");
    double c[3], r2 = 0.0, mag = 0.0;
    for (int i = 0; i < 3; i++) {
        if (bounds_min[i] > bounds_max[i])
            return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_fit: empty box (min > max on axis %d)", i);
        c[i] = 0.5 * ((double)bounds_min[i] + bounds_max[i]);
        double h = 0.5 * ((double)bounds_max[i] - bounds_min[i]);
        r2 += h * h;
        mag = fmax(mag, fmax(fabs(bounds_min[i]), fabs(bounds_max[i])));
    }
    double r = sqrt(r2);
    if (r <= 0.0) r = 1e-3 * (mag > 0.0 ? mag : 1.0);
    /* The sphere of radius r at distance d fills a cone of half angle asin(r/d); it is inside the
     * frustum when that is at most the narrower half field of view. 2% margin for rounding. */
    double half_v = 0.5 * (double)camera->fov_degrees * KDRT__PI / 180.0;
    double half_h = atan(tan(half_v) * (double)camera->width / (double)camera->height);
    double d = 1.02 * r / sin(fmin(half_v, half_h));
    float eye[3], look[3];
    for (int i = 0; i < 3; i++) {
        look[i] = (float)c[i];
        eye[i] = (float)(c[i] - d * (double)camera->forward[i]);
    }
    return kdrt__camera_configure(camera, eye, look, camera->up, camera->fov_degrees, camera->width,
                                  camera->height);
}

kdrt_status kdrt_camera_fit_scene(kdrt_camera *camera, const kdrt_scene *scene)
{
    if (!camera || !scene) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_fit_scene: NULL argument");
    if (scene->triangle_count == 0)
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_fit_scene: the scene has no triangles");
    float lo[3], hi[3];
    kdrt__scene_bounds(scene, lo, hi);
    return kdrt_camera_fit(camera, lo, hi);
}

kdrt_status kdrt_camera_ray(const kdrt_camera *camera, float x, float y, kdrt_ray *ray)
{
    if (!camera || !ray) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_ray: NULL argument");
    if (!isfinite(x) || !isfinite(y))
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_camera_ray: image position is not finite");
    kdrt__camera_ray(camera, x, y, ray);
    return KDRT_OK;
}

#if defined(__SSE2__)
/* kdrt_ray is two 16-byte rows, org + tnear and dir + tfar, which the SSE path stores whole. */
typedef char kdrt__ray_rows[offsetof(kdrt_ray, tnear) == 12 && offsetof(kdrt_ray, dir) == 16 &&
                                    offsetof(kdrt_ray, tfar) == 28 && sizeof(kdrt_ray) == 32
                                ? 1
                                : -1];
#endif

void kdrt__camera_rays(const kdrt_camera *cam, int n, const float *x, const float *y, int lanes, kdrt_ray *rays)
{
#if defined(__SSE2__)
    /* Per lane: d = (corner + x du) + y dv; l = sqrt((d0 d0 + d1 d1) + d2 d2); d *= 1 / l when
     * l > 0 -- kdrt__camera_ray's operations. Callgrind, bunny 512^2 one-shot: 25.9 instructions
     * per camera ray here; with the seeds shade.c now skips, kdrt__trace_camera16 and its camera
     * rays went from 34.7M to 23.1M instructions (44 per pixel). */
    const __m128 org = _mm_setr_ps(cam->eye[0], cam->eye[1], cam->eye[2], 0.0f);
    const __m128 one = _mm_set1_ps(1.0f), zero = _mm_setzero_ps();
    for (int i = 0; i < n; i += 4) {
        const int m = (lanes >> i) & 15;
        if (!m) continue;
        const __m128 X = _mm_loadu_ps(x + i), Y = _mm_loadu_ps(y + i);
        __m128 D[4];
        for (int k = 0; k < 3; k++)
            D[k] = _mm_add_ps(_mm_add_ps(_mm_set1_ps(cam->corner[k]), _mm_mul_ps(X, _mm_set1_ps(cam->du[k]))),
                              _mm_mul_ps(Y, _mm_set1_ps(cam->dv[k])));
        const __m128 L = _mm_sqrt_ps(
            _mm_add_ps(_mm_add_ps(_mm_mul_ps(D[0], D[0]), _mm_mul_ps(D[1], D[1])), _mm_mul_ps(D[2], D[2])));
        const __m128 pos = _mm_cmpgt_ps(L, zero), inv = _mm_div_ps(one, L);
        for (int k = 0; k < 3; k++)
            D[k] = _mm_or_ps(_mm_and_ps(pos, _mm_mul_ps(D[k], inv)), _mm_andnot_ps(pos, D[k]));
        D[3] = _mm_set1_ps(INFINITY);
        _MM_TRANSPOSE4_PS(D[0], D[1], D[2], D[3]);   /* D[j] = dir + tfar of lane j */
        for (int j = 0; j < 4; j++) {
            if (!((m >> j) & 1)) continue;
            _mm_storeu_ps(rays[i + j].org, org);   /* org, tnear = 0 */
            _mm_storeu_ps(rays[i + j].dir, D[j]);  /* dir, tfar = inf */
        }
    }
#else
    for (int i = 0; i < n; i++)
        if ((lanes >> i) & 1) kdrt__camera_ray(cam, x[i], y[i], &rays[i]);
#endif
}
