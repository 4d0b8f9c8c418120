/* scene.c - the scene model: growable arrays of geometry, materials and lights. */
#include "scene/scene.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Indices are 32-bit, KDRT_INVALID_ID is reserved. */
#define KDRT__SCENE_MAX_ITEMS ((size_t)0xfffffffeu)

void kdrt_material_init(kdrt_material *m)
{
    if (!m) return;
    memset(m, 0, sizeof *m);
    for (int i = 0; i < 3; i++) {
        m->diffuse[i] = 0.8f;
        m->transmission_filter[i] = 1.0f;
    }
    m->shininess = 10.0f;
    m->ior = 1.0f;
    m->illum = 2;
}

void kdrt_light_init(kdrt_light *l)
{
    if (!l) return;
    memset(l, 0, sizeof *l);
    l->type = KDRT_LIGHT_POINT;
    l->material = KDRT_INVALID_ID;
    l->direction[1] = -1.0f;
    for (int i = 0; i < 3; i++) l->color[i] = 1.0f;
    l->intensity = 1.0f;
    l->attenuation[0] = 1.0f;
    l->cone_angle = 0.78539816f;
    l->spot_exponent = 1.0f;
}

kdrt_status kdrt__scene_new(kdrt_scene **out)
{
    kdrt_scene *s = calloc(1, sizeof *s);
    if (!s) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory allocating a scene");
    kdrt__ref_init(&s->refs);
    kdrt_material_init(&s->default_material);
    *out = s;
    return KDRT_OK;
}

void kdrt__scene_free(kdrt_scene *s)
{
    if (!s) return;
    if (s->backing_release) {
        s->backing_release(s->backing);
    } else {
        free(s->positions);
        free(s->normals);
        free(s->texcoords);
        free(s->tri_vertex);
        free(s->tri_normal);
        free(s->tri_texcoord);
        free(s->tri_material);
    }
    for (size_t i = 0; i < s->material_count; i++) free(s->material_names[i]);
    free(s->material_names);
    free(s->materials);
    free(s->lights);
    free(s);
}

static kdrt_status grow(void **items, size_t *cap, size_t needed, size_t size)
{
    if (needed > KDRT__SCENE_MAX_ITEMS)
        return kdrt__fail(KDRT_ERR_LIMIT, "more than %zu elements", KDRT__SCENE_MAX_ITEMS);
    if (!kdrt__grow(items, cap, needed, size))
        return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory growing an array to %zu elements", needed);
    return KDRT_OK;
}

kdrt_status kdrt__scene_push_position(kdrt_scene *s, const float p[3])
{
    kdrt_status st = grow((void **)&s->positions, &s->vertex_capacity, s->vertex_count + 1, 3 * sizeof(float));
    if (st) return st;
    memcpy(s->positions + 3 * s->vertex_count++, p, 3 * sizeof(float));
    return KDRT_OK;
}

kdrt_status kdrt__scene_push_normal(kdrt_scene *s, const float n[3])
{
    kdrt_status st = grow((void **)&s->normals, &s->normal_capacity, s->normal_count + 1, 3 * sizeof(float));
    if (st) return st;
    memcpy(s->normals + 3 * s->normal_count++, n, 3 * sizeof(float));
    return KDRT_OK;
}

kdrt_status kdrt__scene_push_texcoord(kdrt_scene *s, const float t[2])
{
    kdrt_status st = grow((void **)&s->texcoords, &s->texcoord_capacity, s->texcoord_count + 1, 2 * sizeof(float));
    if (st) return st;
    memcpy(s->texcoords + 2 * s->texcoord_count++, t, 2 * sizeof(float));
    return KDRT_OK;
}

/* Create an optional per-triangle array lazily, filling earlier triangles with `fill`. */
static kdrt_status ensure_optional(uint32_t **arr, size_t per_tri, size_t count, size_t cap)
{
    if (*arr) return KDRT_OK;
    uint32_t *a = kdrt__malloc_array(cap ? cap : 16, per_tri * sizeof(uint32_t));
    if (!a) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory");
    for (size_t i = 0; i < count * per_tri; i++) a[i] = KDRT_INVALID_ID;
    *arr = a;
    return KDRT_OK;
}

kdrt_status kdrt__scene_push_triangle(kdrt_scene *s, const uint32_t v[3], const uint32_t *vn,
                                      const uint32_t *vt, uint32_t material)
{
    size_t n = s->triangle_count;
    if (n + 1 > s->triangle_capacity) {
        size_t cap = s->triangle_capacity;
        kdrt_status st = grow((void **)&s->tri_vertex, &cap, n + 1, 3 * sizeof(uint32_t));
        if (st) return st;
        /* The optional arrays follow the same capacity. */
        uint32_t **opt[3] = {&s->tri_normal, &s->tri_texcoord, &s->tri_material};
        size_t per[3] = {3, 3, 1};
        for (int k = 0; k < 3; k++) {
            if (!*opt[k]) continue;
            uint32_t *p = kdrt__realloc_array(*opt[k], cap, per[k] * sizeof(uint32_t));
            if (!p) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory");
            *opt[k] = p;
        }
        s->triangle_capacity = cap;
    }
    kdrt_status st;
    if (vn && (st = ensure_optional(&s->tri_normal, 3, n, s->triangle_capacity))) return st;
    if (vt && (st = ensure_optional(&s->tri_texcoord, 3, n, s->triangle_capacity))) return st;
    if (material != KDRT_INVALID_ID &&
        (st = ensure_optional(&s->tri_material, 1, n, s->triangle_capacity))) return st;
    memcpy(s->tri_vertex + 3 * n, v, 3 * sizeof(uint32_t));
    for (int k = 0; k < 3; k++) {
        if (s->tri_normal) s->tri_normal[3 * n + k] = vn ? vn[k] : KDRT_INVALID_ID;
        if (s->tri_texcoord) s->tri_texcoord[3 * n + k] = vt ? vt[k] : KDRT_INVALID_ID;
    }
    if (s->tri_material) s->tri_material[n] = material;
    s->triangle_count = n + 1;
    return KDRT_OK;
}

kdrt_status kdrt__scene_push_material(kdrt_scene *s, const kdrt_material *m, const char *name,
                                      uint32_t *index)
{
    size_t n = s->material_count;
    size_t cap_m = s->material_capacity, cap_n = s->material_capacity;
    kdrt_status st = grow((void **)&s->materials, &cap_m, n + 1, sizeof(kdrt_material));
    if (st) return st;
    st = grow((void **)&s->material_names, &cap_n, n + 1, sizeof(char *));
    if (st) return st;
    s->material_capacity = cap_m < cap_n ? cap_m : cap_n;
    char fallback[32];
    if (!name || !*name) {
        snprintf(fallback, sizeof fallback, "material%zu", n);
        name = fallback;
    }
    size_t len = strlen(name);
    char *copy = malloc(len + 1);
    if (!copy) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory");
    memcpy(copy, name, len + 1);
    s->materials[n] = *m;
    s->material_names[n] = copy;
    s->material_count = n + 1;
    if (index) *index = (uint32_t)n;
    return KDRT_OK;
}

uint32_t kdrt__scene_find_material(const kdrt_scene *s, const char *name)
{
    for (size_t i = 0; i < s->material_count; i++)
        if (strcmp(s->material_names[i], name) == 0) return (uint32_t)i;
    return KDRT_INVALID_ID;
}

void kdrt__scene_bounds(const kdrt_scene *s, float lo[3], float hi[3])
{
    for (int k = 0; k < 3; k++) {
        lo[k] = INFINITY;
        hi[k] = -INFINITY;
    }
    for (size_t i = 0; i < 3 * s->triangle_count; i++) {
        const float *p = s->positions + 3 * (size_t)s->tri_vertex[i];
        for (int k = 0; k < 3; k++) {
            if (p[k] < lo[k]) lo[k] = p[k];
            if (p[k] > hi[k]) hi[k] = p[k];
        }
    }
}

size_t kdrt__scene_memory(const kdrt_scene *s)
{
    size_t bytes = sizeof *s;
    if (!s->backing_release) {
        bytes += s->vertex_capacity * 3 * sizeof(float) + s->normal_capacity * 3 * sizeof(float) +
                 s->texcoord_capacity * 2 * sizeof(float);
        size_t per_tri = 3 + (s->tri_normal ? 3 : 0) + (s->tri_texcoord ? 3 : 0) + (s->tri_material ? 1 : 0);
        bytes += s->triangle_capacity * per_tri * sizeof(uint32_t);
    }
    bytes += s->material_capacity * (sizeof(kdrt_material) + sizeof(char *));
    for (size_t i = 0; i < s->material_count; i++) bytes += strlen(s->material_names[i]) + 1;
    bytes += s->light_capacity * sizeof(kdrt_light);
    return bytes;
}

static void *shrink(void *p, size_t count, size_t size)
{
    if (!p || count == 0) return p;
    void *q = kdrt__realloc_array(p, count, size);
    return q ? q : p;
}

void kdrt__scene_trim(kdrt_scene *s)
{
    if (s->backing_release) return;
    s->positions = shrink(s->positions, s->vertex_count, 3 * sizeof(float));
    if (s->vertex_count) s->vertex_capacity = s->vertex_count;
    s->normals = shrink(s->normals, s->normal_count, 3 * sizeof(float));
    if (s->normal_count) s->normal_capacity = s->normal_count;
    s->texcoords = shrink(s->texcoords, s->texcoord_count, 2 * sizeof(float));
    if (s->texcoord_count) s->texcoord_capacity = s->texcoord_count;
    size_t n = s->triangle_count;
    if (n) {
        s->tri_vertex = shrink(s->tri_vertex, n, 3 * sizeof(uint32_t));
        s->tri_normal = shrink(s->tri_normal, n, 3 * sizeof(uint32_t));
        s->tri_texcoord = shrink(s->tri_texcoord, n, 3 * sizeof(uint32_t));
        s->tri_material = shrink(s->tri_material, n, sizeof(uint32_t));
        s->triangle_capacity = n;
    }
}

const char *kdrt__light_shape_problem(const kdrt_light *l)
{
    if (l->type == KDRT_LIGHT_SPOT) {
        const float *d = l->direction;
        if (d[0] == 0.0f && d[1] == 0.0f && d[2] == 0.0f) return "spot direction is zero";
        if (!(l->cone_angle > 0.0f && l->cone_angle <= 3.14159266f)) return "spot cone_angle not in (0, pi]";
        if (!(l->spot_exponent >= 0.0f)) return "spot_exponent < 0";
    } else if (l->type == KDRT_LIGHT_AREA) {
        /* the renderer samples the parallelogram in float: its area must be nonzero there */
        const float *u = l->edge_u, *v = l->edge_v;
        float c[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
        if ((c[0] == 0.0f && c[1] == 0.0f && c[2] == 0.0f) || !isfinite(c[0]) || !isfinite(c[1]) || !isfinite(c[2]))
            return "area light edges are zero or parallel (no area)";
    }
    return NULL;
}
