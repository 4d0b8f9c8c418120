/* bench_common.h - pieces several benchmark programs share, so that they measure the same thing:
 * bench_progressive's view of a scene, and an Embree scene of a libkdrt scene's triangles. */
#ifndef KDRT_BENCH_COMMON_H
#define KDRT_BENCH_COMMON_H

#include "kdrt.h"

#include <string.h>

#ifdef KDRT_HAVE_EMBREE
#  include <embree3/rtcore.h>
#endif

/* bench_progressive's view: a 45 degree pinhole looking at the box centre from above the +z side,
 * fitted to the scene (kdrt_camera_fit_scene). NULL on failure. */
static inline kdrt_camera *kdrt_bench_fit_camera(const kdrt_tree *tree, uint32_t w, uint32_t h)
{
    kdrt_scene_info si;
    kdrt_scene_get_info(kdrt_tree_scene(tree), &si);
    float c[3], eye[3], up[3] = {0, 1, 0}, d[3] = {0, 0.35f, 1};
    for (int i = 0; i < 3; i++) c[i] = 0.5f * (si.bounds_min[i] + si.bounds_max[i]);
    for (int i = 0; i < 3; i++) eye[i] = c[i] + d[i];
    kdrt_camera *cam = NULL;
    if (kdrt_camera_create(eye, c, up, 45.0f, w, h, &cam) != KDRT_OK) return NULL;
    kdrt_camera_fit_scene(cam, kdrt_tree_scene(tree));
    return cam;
}

#ifdef KDRT_HAVE_EMBREE
/* Embree's ray of a kdrt ray: time 0, every mask bit, no flags. */
static inline void kdrt_bench_embree_ray(struct RTCRay *e, const kdrt_ray *r, unsigned id)
{
    e->org_x = r->org[0], e->org_y = r->org[1], e->org_z = r->org[2];
    e->dir_x = r->dir[0], e->dir_y = r->dir[1], e->dir_z = r->dir[2];
    e->tnear = r->tnear, e->tfar = r->tfar, e->time = 0.0f;
    e->mask = 0xffffffffu, e->id = id, e->flags = 0;
}

/* The same, into lane k of a packet of sixteen (id k). */
static inline void kdrt_bench_embree_ray16(struct RTCRay16 *e, int k, const kdrt_ray *r)
{
    e->org_x[k] = r->org[0], e->org_y[k] = r->org[1], e->org_z[k] = r->org[2];
    e->dir_x[k] = r->dir[0], e->dir_y[k] = r->dir[1], e->dir_z[k] = r->dir[2];
    e->tnear[k] = r->tnear, e->tfar[k] = r->tfar, e->time[k] = 0.0f;
    e->mask[k] = 0xffffffffu, e->id[k] = (unsigned)k, e->flags[k] = 0;
}

/* An Embree scene of the scene's triangles (one triangle geometry, the vertex and index arrays
 * copied), RTC_BUILD_QUALITY_HIGH, committed. The caller times it and releases it. */
static inline RTCScene kdrt_bench_embree_scene(RTCDevice dev, const kdrt_scene *scene, enum RTCSceneFlags flags)
{
    kdrt_scene_info info;
    kdrt_scene_get_info(scene, &info);
    const float *pos;
    const uint32_t *idx;
    kdrt_scene_get_arrays(scene, &pos, &idx);
    RTCScene s = rtcNewScene(dev);
    rtcSetSceneFlags(s, flags);
    rtcSetSceneBuildQuality(s, RTC_BUILD_QUALITY_HIGH);
    RTCGeometry g = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_TRIANGLE);
    rtcSetGeometryBuildQuality(g, RTC_BUILD_QUALITY_HIGH);
    float *vb = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float),
                                        (size_t)info.vertex_count);
    uint32_t *ib = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(uint32_t),
                                           (size_t)info.triangle_count);
    memcpy(vb, pos, 3 * sizeof(float) * (size_t)info.vertex_count);
    memcpy(ib, idx, 3 * sizeof(uint32_t) * (size_t)info.triangle_count);
    rtcCommitGeometry(g);
    rtcAttachGeometry(s, g);
    rtcReleaseGeometry(g);
    rtcCommitScene(s);
    return s;
}
#endif

#endif
