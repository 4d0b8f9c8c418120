/* api/scene.c - public scene functions: argument checks over lib/scene and lib/io. */
#include "io/obj.h"
#include "scene/scene.h"

#include <math.h>
#include <string.h>

#define CHECK_ARG(cond, ...) \
    do { if (!(cond)) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, __VA_ARGS__); } while (0)

void kdrt_load_options_init(kdrt_load_options *o)
{
    if (o) memset(o, 0, sizeof *o);
}

kdrt_status kdrt_scene_load(const char *path, const kdrt_load_options *options, kdrt_scene **out)
{
    if (out) *out = NULL;
    CHECK_ARG(out, "kdrt_scene_load: out is NULL");
    CHECK_ARG(path, "kdrt_scene_load: path is NULL");
    kdrt_load_options defaults;
    if (!options) {
        kdrt_load_options_init(&defaults);
        options = &defaults;
    }
    CHECK_ARG(options->reserved == 0, "kdrt_scene_load: options.reserved must be 0");
    CHECK_ARG((options->flags & ~(KDRT_LOAD_IGNORE_NORMALS | KDRT_LOAD_IGNORE_TEXCOORDS |
                                  KDRT_LOAD_IGNORE_MTL)) == 0,
              "kdrt_scene_load: unknown flags 0x%x", (unsigned)options->flags);
    kdrt__clear_error();
    return kdrt__obj_load(path, options, out);
}

kdrt_status kdrt_scene_create(kdrt_scene **out)
{
    if (out) *out = NULL;
    CHECK_ARG(out, "kdrt_scene_create: out is NULL");
    return kdrt__scene_new(out);
}

void kdrt_scene_retain(kdrt_scene *scene)
{
    if (scene) kdrt__ref_inc(&scene->refs);
}

void kdrt_scene_release(kdrt_scene *scene)
{
    if (scene && kdrt__ref_dec(&scene->refs)) kdrt__scene_free(scene);
}

static bool all_finite(const float *x, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (!isfinite(x[i])) return false;
    return true;
}

kdrt_status kdrt_scene_add_mesh(kdrt_scene *scene, const float *positions, uint32_t vertex_count,
                                const uint32_t *indices, uint32_t triangle_count,
                                const float *normals, const float *texcoords, uint32_t material,
                                uint32_t *first_triangle)
{
    CHECK_ARG(scene, "kdrt_scene_add_mesh: scene is NULL");
    CHECK_ARG(positions || vertex_count == 0, "kdrt_scene_add_mesh: positions is NULL");
    CHECK_ARG(indices || triangle_count == 0, "kdrt_scene_add_mesh: indices is NULL");
    if (scene->frozen)
        return kdrt__fail(KDRT_ERR_INVALID_STATE,
                          "kdrt_scene_add_mesh: a tree was built from this scene; it is frozen");
    CHECK_ARG(material == KDRT_INVALID_ID || material < scene->material_count,
              "kdrt_scene_add_mesh: material %u out of range (%zu materials)", material,
              scene->material_count);
    CHECK_ARG(all_finite(positions, 3 * (size_t)vertex_count),
              "kdrt_scene_add_mesh: positions contain NaN or infinity");
    CHECK_ARG(!normals || all_finite(normals, 3 * (size_t)vertex_count),
              "kdrt_scene_add_mesh: normals contain NaN or infinity");
    CHECK_ARG(!texcoords || all_finite(texcoords, 2 * (size_t)vertex_count),
              "kdrt_scene_add_mesh: texcoords contain NaN or infinity");
    for (size_t i = 0; i < 3 * (size_t)triangle_count; i++)
        CHECK_ARG(indices[i] < vertex_count,
                  "kdrt_scene_add_mesh: index %u at position %zu out of range (%u vertices)",
                  indices[i], i, vertex_count);
    if (scene->vertex_count + vertex_count > 0xfffffffeu ||
        scene->triangle_count + triangle_count > 0xfffffffeu)
        return kdrt__fail(KDRT_ERR_LIMIT, "kdrt_scene_add_mesh: more than 2^32-2 vertices or triangles");

    /* Remember the sizes so a failure part-way can be rolled back: the scene stays unchanged. */
    size_t v0 = scene->vertex_count, n0 = scene->normal_count, t0 = scene->texcoord_count,
           f0 = scene->triangle_count;
    kdrt_status st = KDRT_OK;
    for (uint32_t i = 0; i < vertex_count && !st; i++) {
        st = kdrt__scene_push_position(scene, positions + 3 * (size_t)i);
        if (!st && normals) st = kdrt__scene_push_normal(scene, normals + 3 * (size_t)i);
        if (!st && texcoords) st = kdrt__scene_push_texcoord(scene, texcoords + 2 * (size_t)i);
    }
    for (uint32_t f = 0; f < triangle_count && !st; f++) {
        uint32_t v[3], vn[3], vt[3];
        for (int k = 0; k < 3; k++) {
            uint32_t idx = indices[3 * (size_t)f + k];
            v[k] = (uint32_t)v0 + idx;
            vn[k] = (uint32_t)n0 + idx;
            vt[k] = (uint32_t)t0 + idx;
        }
        st = kdrt__scene_push_triangle(scene, v, normals ? vn : NULL, texcoords ? vt : NULL, material);
    }
    if (st) {
        scene->vertex_count = v0;
        scene->normal_count = n0;
        scene->texcoord_count = t0;
        scene->triangle_count = f0;
        return st;
    }
    if (first_triangle) *first_triangle = (uint32_t)f0;
    return KDRT_OK;
}

static bool material_finite(const kdrt_material *m)
{
    return all_finite(m->ambient, 3) && all_finite(m->diffuse, 3) && all_finite(m->specular, 3) &&
           all_finite(m->emission, 3) && all_finite(m->transmission_filter, 3) &&
           isfinite(m->shininess) && isfinite(m->reflectivity) && isfinite(m->transparency) &&
           isfinite(m->ior);
}

kdrt_status kdrt_scene_add_material(kdrt_scene *scene, const kdrt_material *material,
                                    const char *name, uint32_t *index)
{
    CHECK_ARG(scene && material, "kdrt_scene_add_material: NULL scene or material");
    CHECK_ARG(material_finite(material), "kdrt_scene_add_material: NaN or infinite field");
    return kdrt__scene_push_material(scene, material, name, index);
}

kdrt_status kdrt_scene_set_material(kdrt_scene *scene, uint32_t index, const kdrt_material *material)
{
    CHECK_ARG(scene && material, "kdrt_scene_set_material: NULL scene or material");
    CHECK_ARG(index < scene->material_count, "kdrt_scene_set_material: index %u out of range (%zu materials)",
              index, scene->material_count);
    CHECK_ARG(material_finite(material), "kdrt_scene_set_material: NaN or infinite field");
    scene->materials[index] = *material;
    return KDRT_OK;
}

kdrt_status kdrt_scene_set_default_material(kdrt_scene *scene, const kdrt_material *material)
{
    CHECK_ARG(scene && material, "kdrt_scene_set_default_material: NULL scene or material");
    CHECK_ARG(material_finite(material), "kdrt_scene_set_default_material: NaN or infinite field");
    scene->default_material = *material;
    return KDRT_OK;
}

kdrt_status kdrt_scene_get_default_material(const kdrt_scene *scene, kdrt_material *material)
{
    CHECK_ARG(scene && material, "kdrt_scene_get_default_material: NULL scene or material");
    *material = scene->default_material;
    return KDRT_OK;
}

kdrt_status kdrt_scene_add_light(kdrt_scene *scene, const kdrt_light *light, uint32_t *index)
{
    CHECK_ARG(scene && light, "kdrt_scene_add_light: NULL scene or light");
    CHECK_ARG(light->type >= KDRT_LIGHT_POINT && light->type <= KDRT_LIGHT_TRIANGLES,
              "kdrt_scene_add_light: unknown light type %d", (int)light->type);
    CHECK_ARG(all_finite(light->position, 3) && all_finite(light->direction, 3) &&
                  all_finite(light->edge_u, 3) && all_finite(light->edge_v, 3) &&
                  all_finite(light->color, 3) && all_finite(light->attenuation, 3) &&
                  isfinite(light->intensity) && isfinite(light->cone_angle) &&
                  isfinite(light->spot_exponent),
              "kdrt_scene_add_light: NaN or infinite field");
    CHECK_ARG(light->attenuation[0] >= 0 && light->attenuation[1] >= 0 && light->attenuation[2] >= 0 &&
                  light->attenuation[0] + light->attenuation[1] + light->attenuation[2] > 0,
              "kdrt_scene_add_light: attenuation terms must be >= 0 and not all 0");
    CHECK_ARG(light->type != KDRT_LIGHT_TRIANGLES || light->material < scene->material_count,
              "kdrt_scene_add_light: material %u out of range", light->material);
    const char *shape = kdrt__light_shape_problem(light);
    CHECK_ARG(!shape, "kdrt_scene_add_light: %s", shape);
    size_t cap = scene->light_capacity;
    if (scene->light_count >= 0xfffffffeu) return kdrt__fail(KDRT_ERR_LIMIT, "too many lights");
    if (!kdrt__grow((void **)&scene->lights, &cap, scene->light_count + 1, sizeof(kdrt_light)))
        return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory adding a light");
    scene->light_capacity = cap;
    scene->lights[scene->light_count] = *light;
    if (index) *index = (uint32_t)scene->light_count;
    scene->light_count++;
    return KDRT_OK;
}

kdrt_status kdrt_scene_remove_light(kdrt_scene *scene, uint32_t index)
{
    CHECK_ARG(scene, "kdrt_scene_remove_light: scene is NULL");
    CHECK_ARG(index < scene->light_count, "kdrt_scene_remove_light: index %u out of range (%zu lights)",
              index, scene->light_count);
    memmove(scene->lights + index, scene->lights + index + 1,
            (scene->light_count - index - 1) * sizeof(kdrt_light));
    scene->light_count--;
    return KDRT_OK;
}

kdrt_status kdrt_scene_get_info(const kdrt_scene *scene, kdrt_scene_info *info)
{
    CHECK_ARG(scene && info, "kdrt_scene_get_info: NULL scene or info");
    memset(info, 0, sizeof *info);
    info->triangle_count = scene->triangle_count;
    info->vertex_count = scene->vertex_count;
    info->normal_count = scene->normal_count;
    info->texcoord_count = scene->texcoord_count;
    info->material_count = (uint32_t)scene->material_count;
    info->light_count = (uint32_t)scene->light_count;
    info->warning_count = scene->warning_count;
    info->group_count = scene->group_count;
    kdrt__scene_bounds(scene, info->bounds_min, info->bounds_max);
    info->memory_bytes = kdrt__scene_memory(scene);
    return KDRT_OK;
}

kdrt_status kdrt_scene_get_material(const kdrt_scene *scene, uint32_t index, kdrt_material *material)
{
    CHECK_ARG(scene && material, "kdrt_scene_get_material: NULL scene or material");
    CHECK_ARG(index < scene->material_count, "kdrt_scene_get_material: index %u out of range (%zu materials)",
              index, scene->material_count);
    *material = scene->materials[index];
    return KDRT_OK;
}

const char *kdrt_scene_material_name(const kdrt_scene *scene, uint32_t index)
{
    if (!scene || index >= scene->material_count) return NULL;
    return scene->material_names[index];
}

kdrt_status kdrt_scene_get_light(const kdrt_scene *scene, uint32_t index, kdrt_light *light)
{
    CHECK_ARG(scene && light, "kdrt_scene_get_light: NULL scene or light");
    CHECK_ARG(index < scene->light_count, "kdrt_scene_get_light: index %u out of range (%zu lights)",
              index, scene->light_count);
    *light = scene->lights[index];
    return KDRT_OK;
}

kdrt_status kdrt_scene_get_triangle(const kdrt_scene *scene, uint64_t index, float vertices[9],
                                    uint32_t *material)
{
    CHECK_ARG(scene, "kdrt_scene_get_triangle: scene is NULL");
    CHECK_ARG(index < scene->triangle_count, "kdrt_scene_get_triangle: index %llu out of range (%zu triangles)",
              (unsigned long long)index, scene->triangle_count);
    if (vertices)
        for (int k = 0; k < 3; k++)
            memcpy(vertices + 3 * k, scene->positions + 3 * (size_t)scene->tri_vertex[3 * index + k],
                   3 * sizeof(float));
    if (material) *material = scene->tri_material ? scene->tri_material[index] : KDRT_INVALID_ID;
    return KDRT_OK;
}

kdrt_status kdrt_scene_get_arrays(const kdrt_scene *scene, const float **positions,
                                  const uint32_t **indices)
{
    CHECK_ARG(scene, "kdrt_scene_get_arrays: scene is NULL");
    if (positions) *positions = scene->positions;
    if (indices) *indices = scene->tri_vertex;
    return KDRT_OK;
}
