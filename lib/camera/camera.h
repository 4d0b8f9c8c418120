/* camera.h - the pinhole camera and the small vector helpers the renderer shares with it. */
#ifndef KDRT_CAMERA_H
#define KDRT_CAMERA_H

#include "core/core.h"

#include <math.h>

/* 3-vectors as float[3]; helpers are inline so the shading loop compiles to straight-line code. */
static inline void kdrt__v3_set(float o[3], float x, float y, float z) { o[0] = x; o[1] = y; o[2] = z; }
static inline void kdrt__v3_copy(float o[3], const float a[3]) { o[0] = a[0]; o[1] = a[1]; o[2] = a[2]; }
static inline void kdrt__v3_sub(float o[3], const float a[3], const float b[3])
{
    o[0] = a[0] - b[0]; o[1] = a[1] - b[1]; o[2] = a[2] - b[2];
}
static inline void kdrt__v3_add(float o[3], const float a[3], const float b[3])
{
    o[0] = a[0] + b[0]; o[1] = a[1] + b[1]; o[2] = a[2] + b[2];
}
/* o = a + s*b */
static inline void kdrt__v3_madd(float o[3], const float a[3], float s, const float b[3])
{
    o[0] = a[0] + s * b[0]; o[1] = a[1] + s * b[1]; o[2] = a[2] + s * b[2];
}
static inline void kdrt__v3_scale(float o[3], const float a[3], float s) { o[0] = a[0] * s; o[1] = a[1] * s; o[2] = a[2] * s; }
static inline float kdrt__v3_dot(const float a[3], const float b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
static inline void kdrt__v3_cross(float o[3], const float a[3], const float b[3])
{
    float x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2], z = a[0] * b[1] - a[1] * b[0];
    o[0] = x; o[1] = y; o[2] = z;
}
static inline float kdrt__v3_len(const float a[3]) { return sqrtf(kdrt__v3_dot(a, a)); }
/* Normalise in place; returns the old length (0 leaves a unchanged). */
static inline float kdrt__v3_normalize(float a[3])
{
    float l = kdrt__v3_len(a);
    if (l > 0.0f) kdrt__v3_scale(a, a, 1.0f / l);
    return l;
}
static inline bool kdrt__v3_finite(const float a[3]) { return isfinite(a[0]) && isfinite(a[1]) && isfinite(a[2]); }

struct kdrt_camera {
    kdrt__refcount refs;
    float eye[3], look_at[3], up[3];
    float fov_degrees;               /* vertical, in (0, 180) */
    uint32_t width, height;

    /* Derived by kdrt__camera_update(): an orthonormal basis (forward, right, up_ortho) and the
     * image plane at distance 1: dir(x, y) = corner + x*du + y*dv for image coordinates x, y
     * (pixel i spans [i, i+1), its centre is i + 0.5; y grows downwards). */
    float forward[3], right[3], up_ortho[3];
    float corner[3], du[3], dv[3];
};

/* Validate eye/look_at/up/fov/size and recompute the derived fields. On failure the camera is
 * unchanged and KDRT_ERR_INVALID_ARGUMENT is returned (with the detail recorded). */
kdrt_status kdrt__camera_configure(kdrt_camera *cam, const float eye[3], const float look_at[3],
                                   const float up[3], float fov_degrees, uint32_t width,
                                   uint32_t height);

/* Primary ray through image point (x, y): origin at the eye, unit direction, [0, inf). */
static inline void kdrt__camera_ray(const kdrt_camera *cam, float x, float y, kdrt_ray *ray)
{
    float d[3];
    for (int i = 0; i < 3; i++) d[i] = cam->corner[i] + x * cam->du[i] + y * cam->dv[i];
    kdrt__v3_normalize(d);
    kdrt__v3_copy(ray->org, cam->eye);
    kdrt__v3_copy(ray->dir, d);
    ray->tnear = 0.0f;
    ray->tfar = INFINITY;
}

/* kdrt__camera_ray for the lanes set of n <= 16 image points (x[i], y[i]), i < n, into rays[i];
 * the other rays are not written. Four at a time in SSE lanes where available, with the same
 * float operations in the same order, so every ray is bit for bit kdrt__camera_ray's. x and y
 * must hold n readable values (unused lanes are computed and dropped). */
void kdrt__camera_rays(const kdrt_camera *cam, int n, const float *x, const float *y, int lanes, kdrt_ray *rays);

#endif
