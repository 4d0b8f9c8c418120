/* test_scene.c - the programmatic scene API: meshes, materials, lights, queries, lifetime. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>
#include <math.h>
#include <string.h>

#include "kdrt.h"
#include "scene/scene.h"
#include "testutil.h"

/* A unit square in z = 0 as two triangles, and a triangle above it. */
static const float square_pos[12] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
static const uint32_t square_idx[6] = {0, 1, 2, 0, 2, 3};
static const float square_nrm[12] = {0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0, 1};
static const float square_uv[8] = {0, 0, 1, 0, 1, 1, 0, 1};

static kdrt_scene *new_scene(void)
{
    kdrt_scene *s = NULL;
    assert_int_equal(kdrt_scene_create(&s), KDRT_OK);
    assert_non_null(s);
    return s;
}

static kdrt_scene_info info_of(const kdrt_scene *s)
{
    kdrt_scene_info info;
    assert_int_equal(kdrt_scene_get_info(s, &info), KDRT_OK);
    return info;
}

static void test_create_empty(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    kdrt_scene_info info = info_of(s);
    assert_int_equal(info.triangle_count, 0);
    assert_int_equal(info.vertex_count, 0);
    assert_int_equal(info.material_count, 0);
    assert_int_equal(info.light_count, 0);
    assert_int_equal(info.warning_count, 0);
    assert_int_equal(info.group_count, 0);
    for (int k = 0; k < 3; k++) assert_true(info.bounds_min[k] > info.bounds_max[k]);
    assert_true(info.memory_bytes >= sizeof(struct kdrt_scene));
    kdrt_scene_release(s);
    assert_int_equal(kdrt_scene_create(NULL), KDRT_ERR_INVALID_ARGUMENT);
}

static void test_add_mesh_positions_only(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    uint32_t first = 99;
    assert_int_equal(kdrt_scene_add_mesh(s, square_pos, 4, square_idx, 2, NULL, NULL, KDRT_INVALID_ID, &first),
                     KDRT_OK);
    assert_int_equal(first, 0);
    kdrt_scene_info info = info_of(s);
    assert_int_equal(info.triangle_count, 2);
    assert_int_equal(info.vertex_count, 4);
    assert_int_equal(info.normal_count, 0);
    assert_int_equal(info.texcoord_count, 0);
    assert_null(s->tri_normal);
    assert_null(s->tri_texcoord);
    assert_null(s->tri_material);
    /* a second mesh: indices are local to it, triangles numbered on */
    const float tri[9] = {0, 0, 2, 1, 0, 2, 0, 1, 3};
    const uint32_t idx[3] = {2, 1, 0};
    assert_int_equal(kdrt_scene_add_mesh(s, tri, 3, idx, 1, NULL, NULL, KDRT_INVALID_ID, &first), KDRT_OK);
    assert_int_equal(first, 2);
    float v[9];
    uint32_t m = 0;
    assert_int_equal(kdrt_scene_get_triangle(s, 2, v, &m), KDRT_OK);
    assert_true(v[0] == 0 && v[1] == 1 && v[2] == 3); /* vertex 2 of the second mesh first */
    assert_true(v[6] == 0 && v[7] == 0 && v[8] == 2);
    assert_int_equal(m, KDRT_INVALID_ID);
    info = info_of(s);
    assert_true(info.bounds_min[0] == 0 && info.bounds_max[0] == 1);
    assert_true(info.bounds_min[2] == 0 && info.bounds_max[2] == 3);
    const float *pos = NULL;
    const uint32_t *ind = NULL;
    assert_int_equal(kdrt_scene_get_arrays(s, &pos, &ind), KDRT_OK);
    assert_non_null(pos);
    assert_int_equal(ind[6], 4 + 2);
    assert_true(pos[3 * ind[8] + 2] == 2);
    assert_int_equal(kdrt_scene_get_triangle(s, 3, v, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_get_triangle(s, 0, NULL, NULL), KDRT_OK);
    kdrt_scene_release(s);
}

static void test_add_mesh_normals_texcoords(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    /* first without, then with: earlier triangles get "no normal" */
    assert_int_equal(kdrt_scene_add_mesh(s, square_pos, 4, square_idx, 2, NULL, NULL, KDRT_INVALID_ID, NULL),
                     KDRT_OK);
    assert_int_equal(kdrt_scene_add_mesh(s, square_pos, 4, square_idx, 2, square_nrm, NULL, KDRT_INVALID_ID, NULL),
                     KDRT_OK);
    assert_int_equal(kdrt_scene_add_mesh(s, square_pos, 4, square_idx, 2, square_nrm, square_uv, KDRT_INVALID_ID,
                                         NULL),
                     KDRT_OK);
    kdrt_scene_info info = info_of(s);
    assert_int_equal(info.triangle_count, 6);
    assert_int_equal(info.vertex_count, 12);
    assert_int_equal(info.normal_count, 8);
    assert_int_equal(info.texcoord_count, 4);
    assert_non_null(s->tri_normal);
    assert_non_null(s->tri_texcoord);
    assert_int_equal(s->tri_normal[0], KDRT_INVALID_ID);
    assert_int_equal(s->tri_normal[3 * 2], 0);
    assert_int_equal(s->tri_normal[3 * 4 + 1], 4 + 1); /* third mesh: normals 4..7 */
    assert_int_equal(s->tri_texcoord[3 * 2], KDRT_INVALID_ID);
    assert_int_equal(s->tri_texcoord[3 * 5 + 2], 3);
    assert_true(s->texcoords[2 * 2] == 1 && s->texcoords[2 * 2 + 1] == 1);
    kdrt_scene_release(s);
}

static void test_add_mesh_rejects_and_rolls_back(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    assert_int_equal(kdrt_scene_add_mesh(s, square_pos, 4, square_idx, 2, NULL, NULL, KDRT_INVALID_ID, NULL),
                     KDRT_OK);
    kdrt_scene_info before = info_of(s);
    uint32_t first = 77;
    /* index out of range */
    const uint32_t bad_idx[6] = {0, 1, 2, 0, 2, 4};
    assert_int_equal(kdrt_scene_add_mesh(s, square_pos, 4, bad_idx, 2, NULL, NULL, KDRT_INVALID_ID, &first),
                     KDRT_ERR_INVALID_ARGUMENT);
    assert_non_null(strstr(kdrt_last_error(), "out of range"));
    assert_int_equal(first, 77);
    /* NaN and infinity in positions, normals, texcoords */
    float nan_pos[12];
    memcpy(nan_pos, square_pos, sizeof nan_pos);
    nan_pos[7] = NAN;
    assert_int_equal(kdrt_scene_add_mesh(s, nan_pos, 4, square_idx, 2, NULL, NULL, KDRT_INVALID_ID, NULL),
                     KDRT_ERR_INVALID_ARGUMENT);
    nan_pos[7] = INFINITY;
    assert_int_equal(kdrt_scene_add_mesh(s, nan_pos, 4, square_idx, 2, NULL, NULL, KDRT_INVALID_ID, NULL),
                     KDRT_ERR_INVALID_ARGUMENT);
    float nan_nrm[12];
    memcpy(nan_nrm, square_nrm, sizeof nan_nrm);
    nan_nrm[0] = NAN;
    assert_int_equal(kdrt_scene_add_mesh(s, square_pos, 4, square_idx, 2, nan_nrm, NULL, KDRT_INVALID_ID, NULL),
                     KDRT_ERR_INVALID_ARGUMENT);
    float nan_uv[8];
    memcpy(nan_uv, square_uv, sizeof nan_uv);
    nan_uv[5] = -NAN;
    assert_int_equal(kdrt_scene_add_mesh(s, square_pos, 4, square_idx, 2, NULL, nan_uv, KDRT_INVALID_ID, NULL),
                     KDRT_ERR_INVALID_ARGUMENT);
    /* NULL arrays, material out of range */
    assert_int_equal(kdrt_scene_add_mesh(s, NULL, 4, square_idx, 2, NULL, NULL, KDRT_INVALID_ID, NULL),
                     KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_add_mesh(s, square_pos, 4, NULL, 2, NULL, NULL, KDRT_INVALID_ID, NULL),
                     KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_add_mesh(s, square_pos, 4, square_idx, 2, NULL, NULL, 0, NULL),
                     KDRT_ERR_INVALID_ARGUMENT);
    /* none of it changed the scene */
    kdrt_scene_info after = info_of(s);
    assert_int_equal(after.triangle_count, before.triangle_count);
    assert_int_equal(after.vertex_count, before.vertex_count);
    assert_int_equal(after.normal_count, 0);
    assert_int_equal(after.texcoord_count, 0);
    assert_null(s->tri_normal);
    /* empty meshes are fine */
    assert_int_equal(kdrt_scene_add_mesh(s, NULL, 0, NULL, 0, NULL, NULL, KDRT_INVALID_ID, NULL), KDRT_OK);
    kdrt_scene_release(s);
}

static void test_frozen_scene(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    s->frozen = true; /* what kdrt_tree_build does */
    assert_int_equal(kdrt_scene_add_mesh(s, square_pos, 4, square_idx, 2, NULL, NULL, KDRT_INVALID_ID, NULL),
                     KDRT_ERR_INVALID_STATE);
    assert_non_null(strstr(kdrt_last_error(), "frozen"));
    assert_int_equal(info_of(s).triangle_count, 0);
    /* lights may still change */
    kdrt_light l;
    kdrt_light_init(&l);
    assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_OK);
    assert_int_equal(kdrt_scene_remove_light(s, 0), KDRT_OK);
    kdrt_scene_release(s);
}

static void test_materials(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    kdrt_material m;
    kdrt_material_init(&m);
    m.diffuse[0] = 0.25f;
    uint32_t idx = 99;
    assert_int_equal(kdrt_scene_add_material(s, &m, "red", &idx), KDRT_OK);
    assert_int_equal(idx, 0);
    m.diffuse[0] = 0.5f;
    assert_int_equal(kdrt_scene_add_material(s, &m, NULL, &idx), KDRT_OK);
    assert_int_equal(idx, 1);
    assert_int_equal(kdrt_scene_add_material(s, &m, "", NULL), KDRT_OK);
    assert_string_equal(kdrt_scene_material_name(s, 0), "red");
    assert_string_equal(kdrt_scene_material_name(s, 1), "material1");
    assert_string_equal(kdrt_scene_material_name(s, 2), "material2");
    assert_null(kdrt_scene_material_name(s, 3));
    assert_null(kdrt_scene_material_name(NULL, 0));
    assert_int_equal(info_of(s).material_count, 3);

    kdrt_material got;
    assert_int_equal(kdrt_scene_get_material(s, 0, &got), KDRT_OK);
    assert_true(got.diffuse[0] == 0.25f);
    assert_int_equal(kdrt_scene_get_material(s, 3, &got), KDRT_ERR_INVALID_ARGUMENT);

    m.specular[1] = 0.75f;
    assert_int_equal(kdrt_scene_set_material(s, 0, &m), KDRT_OK);
    assert_int_equal(kdrt_scene_get_material(s, 0, &got), KDRT_OK);
    assert_memory_equal(&got, &m, sizeof m);
    assert_string_equal(kdrt_scene_material_name(s, 0), "red"); /* set keeps the name */
    assert_int_equal(kdrt_scene_set_material(s, 3, &m), KDRT_ERR_INVALID_ARGUMENT);

    kdrt_material bad = m;
    bad.shininess = NAN;
    assert_int_equal(kdrt_scene_add_material(s, &bad, "nan", NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_set_material(s, 0, &bad), KDRT_ERR_INVALID_ARGUMENT);
    bad = m;
    bad.emission[2] = INFINITY;
    assert_int_equal(kdrt_scene_add_material(s, &bad, "inf", NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(info_of(s).material_count, 3);

    /* meshes refer to materials by index */
    assert_int_equal(kdrt_scene_add_mesh(s, square_pos, 4, square_idx, 2, NULL, NULL, 2, NULL), KDRT_OK);
    assert_int_equal(kdrt_scene_add_mesh(s, square_pos, 4, square_idx, 2, NULL, NULL, KDRT_INVALID_ID, NULL),
                     KDRT_OK);
    uint32_t mat = 0;
    assert_int_equal(kdrt_scene_get_triangle(s, 1, NULL, &mat), KDRT_OK);
    assert_int_equal(mat, 2);
    assert_int_equal(kdrt_scene_get_triangle(s, 3, NULL, &mat), KDRT_OK);
    assert_int_equal(mat, KDRT_INVALID_ID);
    kdrt_scene_release(s);
}

static void test_lights(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    kdrt_light l;
    kdrt_light_init(&l);
    uint32_t idx = 99;
    for (int i = 0; i < 3; i++) {
        l.position[0] = (float)i;
        assert_int_equal(kdrt_scene_add_light(s, &l, &idx), KDRT_OK);
        assert_int_equal(idx, (uint32_t)i);
    }
    assert_int_equal(info_of(s).light_count, 3);
    kdrt_light got;
    assert_int_equal(kdrt_scene_get_light(s, 1, &got), KDRT_OK);
    assert_true(got.position[0] == 1.0f);
    /* removing moves later lights down */
    assert_int_equal(kdrt_scene_remove_light(s, 0), KDRT_OK);
    assert_int_equal(info_of(s).light_count, 2);
    assert_int_equal(kdrt_scene_get_light(s, 0, &got), KDRT_OK);
    assert_true(got.position[0] == 1.0f);
    assert_int_equal(kdrt_scene_get_light(s, 1, &got), KDRT_OK);
    assert_true(got.position[0] == 2.0f);
    assert_int_equal(kdrt_scene_get_light(s, 2, &got), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_remove_light(s, 2), KDRT_ERR_INVALID_ARGUMENT);

    /* invalid lights */
    kdrt_light bad = l;
    bad.type = 7;
    assert_int_equal(kdrt_scene_add_light(s, &bad, NULL), KDRT_ERR_INVALID_ARGUMENT);
    bad = l;
    bad.intensity = NAN;
    assert_int_equal(kdrt_scene_add_light(s, &bad, NULL), KDRT_ERR_INVALID_ARGUMENT);
    bad = l;
    bad.direction[2] = INFINITY;
    assert_int_equal(kdrt_scene_add_light(s, &bad, NULL), KDRT_ERR_INVALID_ARGUMENT);
    bad = l;
    bad.attenuation[0] = 0;
    assert_int_equal(kdrt_scene_add_light(s, &bad, NULL), KDRT_ERR_INVALID_ARGUMENT);
    bad.attenuation[1] = -1;
    assert_int_equal(kdrt_scene_add_light(s, &bad, NULL), KDRT_ERR_INVALID_ARGUMENT);
    /* spot lights need a direction, a cone in (0, pi] and an exponent >= 0 */
    bad = l;
    bad.type = KDRT_LIGHT_SPOT;
    assert_int_equal(kdrt_scene_add_light(s, &bad, NULL), KDRT_OK);   /* the defaults are valid */
    assert_int_equal(kdrt_scene_remove_light(s, 2), KDRT_OK);
    bad.direction[0] = bad.direction[1] = bad.direction[2] = 0.0f;
    assert_int_equal(kdrt_scene_add_light(s, &bad, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_non_null(strstr(kdrt_last_error(), "direction is zero"));
    bad.direction[1] = -1.0f;
    bad.cone_angle = 0.0f;
    assert_int_equal(kdrt_scene_add_light(s, &bad, NULL), KDRT_ERR_INVALID_ARGUMENT);
    bad.cone_angle = 4.0f;
    assert_int_equal(kdrt_scene_add_light(s, &bad, NULL), KDRT_ERR_INVALID_ARGUMENT);
    bad.cone_angle = 0.5f;
    bad.spot_exponent = -1.0f;
    assert_int_equal(kdrt_scene_add_light(s, &bad, NULL), KDRT_ERR_INVALID_ARGUMENT);
    /* area lights need two non-parallel edges */
    bad = l;
    bad.type = KDRT_LIGHT_AREA;
    bad.edge_u[0] = 1.0f;
    bad.edge_v[0] = 2.0f;   /* parallel to edge_u */
    assert_int_equal(kdrt_scene_add_light(s, &bad, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_non_null(strstr(kdrt_last_error(), "no area"));
    bad.edge_v[0] = 0.0f;
    bad.edge_v[2] = 1e-30f;
    bad.edge_u[0] = 1e-30f;   /* a nonzero cross product in double, 0 in float: no area */
    assert_int_equal(kdrt_scene_add_light(s, &bad, NULL), KDRT_ERR_INVALID_ARGUMENT);
    bad.edge_u[0] = 1.0f;
    bad.edge_v[2] = 1.0f;
    assert_int_equal(kdrt_scene_add_light(s, &bad, NULL), KDRT_OK);
    assert_int_equal(kdrt_scene_remove_light(s, 2), KDRT_OK);
    bad = l;
    bad.type = KDRT_LIGHT_TRIANGLES;
    bad.material = 0; /* no materials yet */
    assert_int_equal(kdrt_scene_add_light(s, &bad, NULL), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_material m;
    kdrt_material_init(&m);
    m.emission[0] = 5;
    assert_int_equal(kdrt_scene_add_material(s, &m, "lamp", NULL), KDRT_OK);
    assert_int_equal(kdrt_scene_add_light(s, &bad, &idx), KDRT_OK);
    assert_int_equal(idx, 2);
    bad.type = KDRT_LIGHT_AREA;
    bad.edge_u[0] = bad.edge_v[2] = 0.5f;
    assert_int_equal(kdrt_scene_add_light(s, &bad, NULL), KDRT_OK);
    assert_int_equal(info_of(s).light_count, 4);
    kdrt_scene_release(s);
}

static void test_info_bounds_ignore_unused_vertices(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    /* vertex 3 (far away) is used by no triangle */
    const float pos[12] = {0, 0, 0, 1, 0, 0, 0, 2, 0, 100, 100, 100};
    const uint32_t idx[3] = {0, 1, 2};
    assert_int_equal(kdrt_scene_add_mesh(s, pos, 4, idx, 1, NULL, NULL, KDRT_INVALID_ID, NULL), KDRT_OK);
    kdrt_scene_info info = info_of(s);
    assert_int_equal(info.vertex_count, 4);
    assert_true(info.bounds_max[0] == 1 && info.bounds_max[1] == 2 && info.bounds_max[2] == 0);
    assert_true(info.bounds_min[0] == 0 && info.bounds_min[1] == 0 && info.bounds_min[2] == 0);
    /* memory grows with content */
    uint64_t small = info.memory_bytes;
    for (int i = 0; i < 100; i++)
        assert_int_equal(kdrt_scene_add_mesh(s, pos, 4, idx, 1, square_nrm, NULL, KDRT_INVALID_ID, NULL), KDRT_OK);
    assert_true(info_of(s).memory_bytes > small);
    kdrt_scene_release(s);
}

static void test_retain_release(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    kdrt_scene_retain(s);
    kdrt_scene_retain(s);
    assert_int_equal(s->refs.count, 3);
    kdrt_scene_release(s);
    kdrt_scene_release(s);
    assert_int_equal(s->refs.count, 1);
    /* still usable with one reference left */
    assert_int_equal(kdrt_scene_add_mesh(s, square_pos, 4, square_idx, 2, NULL, NULL, KDRT_INVALID_ID, NULL),
                     KDRT_OK);
    kdrt_scene_release(s); /* frees (checked by the sanitizer builds) */
    kdrt_scene_retain(NULL);
    kdrt_scene_release(NULL);
}

static void test_null_handles(void **state)
{
    (void)state;
    kdrt_scene *s = new_scene();
    kdrt_material m;
    kdrt_material_init(&m);
    kdrt_light l;
    kdrt_light_init(&l);
    kdrt_scene_info info;
    float v[9];
    const float *pos;
    uint32_t idx;
    assert_int_equal(kdrt_scene_add_mesh(NULL, square_pos, 4, square_idx, 2, NULL, NULL, KDRT_INVALID_ID, &idx),
                     KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_add_material(NULL, &m, "x", &idx), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_add_material(s, NULL, "x", &idx), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_set_material(NULL, 0, &m), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_add_material(s, &m, "x", NULL), KDRT_OK);
    assert_int_equal(kdrt_scene_set_material(s, 0, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_get_material(NULL, 0, &m), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_get_material(s, 0, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_add_light(NULL, &l, &idx), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_add_light(s, NULL, &idx), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_remove_light(NULL, 0), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_get_light(NULL, 0, &l), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_OK);
    assert_int_equal(kdrt_scene_get_light(s, 0, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_get_info(NULL, &info), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_get_info(s, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_get_triangle(NULL, 0, v, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_get_arrays(NULL, &pos, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_null(kdrt_scene_material_name(NULL, 0));
    kdrt_material_init(NULL);
    kdrt_light_init(NULL);
    kdrt_scene_release(s);
}

static void test_material_defaults(void **state)
{
    (void)state;
    kdrt_material m;
    memset(&m, 0x5a, sizeof m);
    kdrt_material_init(&m);
    for (int k = 0; k < 3; k++) {
        assert_true(m.ambient[k] == 0.0f);
        assert_true(m.diffuse[k] == 0.8f);
        assert_true(m.specular[k] == 0.0f);
        assert_true(m.emission[k] == 0.0f);
        assert_true(m.transmission_filter[k] == 1.0f);
    }
    assert_true(m.shininess == 10.0f);
    assert_true(m.reflectivity == 0.0f);
    assert_true(m.transparency == 0.0f);
    assert_true(m.ior == 1.0f);
    assert_int_equal(m.illum, 2);
}

static void test_light_defaults(void **state)
{
    (void)state;
    kdrt_light l;
    memset(&l, 0x5a, sizeof l);
    kdrt_light_init(&l);
    assert_int_equal(l.type, KDRT_LIGHT_POINT);
    assert_int_equal(l.material, KDRT_INVALID_ID);
    for (int k = 0; k < 3; k++) {
        assert_true(l.position[k] == 0.0f);
        assert_true(l.color[k] == 1.0f);
        assert_true(l.edge_u[k] == 0.0f && l.edge_v[k] == 0.0f);
    }
    assert_true(l.intensity == 1.0f);
    assert_true(l.attenuation[0] == 1.0f && l.attenuation[1] == 0.0f && l.attenuation[2] == 0.0f);
    assert_true(fabsf(l.cone_angle - 0.78539816f) < 1e-7f);
    assert_true(l.spot_exponent == 1.0f);
    /* the spot axis is a usable direction */
    float len = sqrtf(l.direction[0] * l.direction[0] + l.direction[1] * l.direction[1] +
                      l.direction[2] * l.direction[2]);
    assert_true(len > 0.5f);
    kdrt_load_options o;
    memset(&o, 0x5a, sizeof o);
    kdrt_load_options_init(&o);
    assert_null(o.warning);
    assert_null(o.warning_user);
    assert_int_equal(o.flags, 0);
    assert_int_equal(o.reserved, 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_create_empty),
        cmocka_unit_test(test_add_mesh_positions_only),
        cmocka_unit_test(test_add_mesh_normals_texcoords),
        cmocka_unit_test(test_add_mesh_rejects_and_rolls_back),
        cmocka_unit_test(test_frozen_scene),
        cmocka_unit_test(test_materials),
        cmocka_unit_test(test_lights),
        cmocka_unit_test(test_info_bounds_ignore_unused_vertices),
        cmocka_unit_test(test_retain_release),
        cmocka_unit_test(test_null_handles),
        cmocka_unit_test(test_material_defaults),
        cmocka_unit_test(test_light_defaults),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
