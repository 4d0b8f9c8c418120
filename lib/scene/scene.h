/* scene.h - the internal scene model: what kdrt_scene holds.
 *
 * Model no more than the scene needs: normals and texcoords (and their per-corner index arrays)
 * exist only when some face in the input referenced them; tri_material exists only when some
 * triangle has a non-default material. */
#ifndef KDRT_SCENE_H
#define KDRT_SCENE_H

#include "core/core.h"

struct kdrt_scene {
    kdrt__refcount refs;
    bool frozen;                 /* a tree was built: no more geometry */

    size_t vertex_count, vertex_capacity;
    float *positions;            /* vertex_count * 3 */
    size_t normal_count, normal_capacity;
    float *normals;              /* normal_count * 3, or NULL */
    size_t texcoord_count, texcoord_capacity;
    float *texcoords;            /* texcoord_count * 2, or NULL */

    size_t triangle_count, triangle_capacity;
    uint32_t *tri_vertex;        /* triangle_count * 3 indices into positions */
    uint32_t *tri_normal;        /* triangle_count * 3 indices into normals, KDRT_INVALID_ID = none; or NULL */
    uint32_t *tri_texcoord;      /* triangle_count * 3 into texcoords, KDRT_INVALID_ID = none; or NULL */
    uint32_t *tri_material;      /* triangle_count, KDRT_INVALID_ID = default; or NULL (all default) */

    size_t material_count, material_capacity;
    kdrt_material *materials;
    kdrt_material default_material;  /* triangles without a material (kdrt_scene_set_default_material) */
    char **material_names;       /* material_count strings, owned */

    size_t light_count, light_capacity;
    kdrt_light *lights;

    uint32_t warning_count;
    uint32_t group_count;

    /* When the geometry arrays (positions .. tri_material) live in memory the scene does not own
     * (a memory-mapped .kdtree file), backing_release(backing) is called once on free instead of
     * freeing them; such a scene is frozen. Materials and lights are always heap-owned. */
    void *backing;
    void (*backing_release)(void *backing);
};

kdrt_status kdrt__scene_new(kdrt_scene **out);
void kdrt__scene_free(kdrt_scene *scene);

/* Appending primitives for the loaders. They grow the arrays (amortised O(1)) and return
 * KDRT_ERR_OUT_OF_MEMORY or KDRT_ERR_LIMIT (more than 2^32-2 elements). */
kdrt_status kdrt__scene_push_position(kdrt_scene *s, const float p[3]);
kdrt_status kdrt__scene_push_normal(kdrt_scene *s, const float n[3]);
kdrt_status kdrt__scene_push_texcoord(kdrt_scene *s, const float t[2]);
/* vn / vt may be NULL (no normals / texcoords on this triangle). material KDRT_INVALID_ID = default. */
kdrt_status kdrt__scene_push_triangle(kdrt_scene *s, const uint32_t v[3], const uint32_t *vn,
                                      const uint32_t *vt, uint32_t material);
/* Append a material by name; returns its index in *index. */
kdrt_status kdrt__scene_push_material(kdrt_scene *s, const kdrt_material *m, const char *name,
                                      uint32_t *index);
/* Index of the material with this name, or KDRT_INVALID_ID. */
uint32_t kdrt__scene_find_material(const kdrt_scene *s, const char *name);

/* Bounding box of the vertices referenced by triangles. */
void kdrt__scene_bounds(const kdrt_scene *s, float lo[3], float hi[3]);

/* What is wrong with a spot or area light's shape (a zero spot direction, a cone outside
 * (0, pi], a negative spot exponent, area edges without area in float), or NULL. Shared by
 * kdrt_scene_add_light and the .kdtree reader. */
const char *kdrt__light_shape_problem(const kdrt_light *l);
size_t kdrt__scene_memory(const kdrt_scene *s);

/* Shrink arrays to their size after loading. */
void kdrt__scene_trim(kdrt_scene *s);

#endif
