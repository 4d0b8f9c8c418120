/* test_format.c - the .kdtree file (spec/kdtree-format.md): round trips with bit-identical hits,
 * golden files (valid ones and one invalid file per rejection rule, tests/golden/MANIFEST),
 * truncation at every length and single-bit flips at every bit of a small file, version rules,
 * determinism across thread counts, atomic saves, NULL arguments.
 *
 * Built twice: in the unit suite, and with -DKDRT_FORMAT_SLOW in the slow suite
 * (tests/cli/meson.build), which adds the large shared scenes to the round trip. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>
#include <dirent.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "io/kdtree_file.h"
#include "kdrt.h"
#include "kdtree/kdtree.h"
#include "scene/scene.h"
#include "testutil.h"

/* ------------------------------------------------------------------------------------------ */
/* Helpers                                                                                     */
/* ------------------------------------------------------------------------------------------ */

static uint64_t rng_state = 0x9e3779b97f4a7c15ull;
static float rng_float(void)
{
    rng_state = rng_state * 6364136223846793005ull + 1442695040888963407ull;
    return (float)(rng_state >> 40) * (1.0f / 16777216.0f);
}

static char *tmp_path(const char *name)
{
    static char buf[4][512];
    static int slot;
    char *p = buf[slot++ & 3];
    snprintf(p, 512, "%s/%s", kdrt_test_tmpdir(), name);
    return p;
}

static uint8_t *read_file(const char *path, size_t *size)
{
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    uint8_t *d = malloc(n > 0 ? (size_t)n : 1);
    assert_non_null(d);
    assert_int_equal(fread(d, 1, (size_t)n, f), (size_t)n);
    fclose(f);
    *size = (size_t)n;
    return d;
}

static void write_file(const char *path, const uint8_t *d, size_t n)
{
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    assert_int_equal(fwrite(d, 1, n, f), n);
    assert_int_equal(fclose(f), 0);
}

/* A unit cube (12 triangles) with normals, texcoords, two materials, a per-triangle material
 * array and two lights: every optional section is present. */
static kdrt_scene *make_cube(void)
{
    static const float p[8 * 3] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0, 0, 0, 1, 1, 0, 1, 1, 1, 1, 0, 1, 1};
    static const uint32_t f[12 * 3] = {0, 2, 1, 0, 3, 2, 4, 5, 6, 4, 6, 7, 0, 1, 5, 0, 5, 4,
                                       1, 2, 6, 1, 6, 5, 2, 3, 7, 2, 7, 6, 3, 0, 4, 3, 4, 7};
    float n[8 * 3], t[8 * 2];
    for (int i = 0; i < 8; i++) {
        for (int k = 0; k < 3; k++) n[3 * i + k] = p[3 * i + k] - 0.5f;
        t[2 * i] = p[3 * i];
        t[2 * i + 1] = p[3 * i + 1];
    }
    kdrt_scene *s = NULL;
    assert_int_equal(kdrt_scene_create(&s), KDRT_OK);
    kdrt_material m;
    kdrt_material_init(&m);
    uint32_t red, light_mat;
    m.diffuse[0] = 0.9f;
    assert_int_equal(kdrt_scene_add_material(s, &m, "red", &red), KDRT_OK);
    m.emission[0] = m.emission[1] = m.emission[2] = 4.0f;
    assert_int_equal(kdrt_scene_add_material(s, &m, "lamp", &light_mat), KDRT_OK);
    assert_int_equal(kdrt_scene_add_mesh(s, p, 8, f, 6, n, t, red, NULL), KDRT_OK);
    assert_int_equal(kdrt_scene_add_mesh(s, p, 8, f + 18, 6, NULL, NULL, KDRT_INVALID_ID, NULL), KDRT_OK);
    kdrt_light l;
    kdrt_light_init(&l);
    l.position[1] = 3.0f;
    assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_OK);
    l.type = KDRT_LIGHT_TRIANGLES;
    l.material = light_mat;
    assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_OK);
    return s;
}

static kdrt_tree *build(kdrt_scene *s, int threads)
{
    kdrt_build_options o;
    kdrt_build_options_init(&o);
    o.threads = threads;
    kdrt_tree *t = NULL;
    kdrt_status st = kdrt_tree_build(s, &o, &t);
    if (st) fail_msg("build: %s", kdrt_last_error());
    return t;
}

static void assert_same_array(const void *a, const void *b, size_t bytes, const char *what)
{
    if (bytes == 0) return;
    if (!a || !b || memcmp(a, b, bytes) != 0) fail_msg("%s differs after loading", what);
}

/* Everything a tree and its scene hold must come back bit for bit. */
static void assert_same_tree(const kdrt_tree *a, const kdrt_tree *b)
{
    assert_int_equal(a->node_count, b->node_count);
    assert_int_equal(a->leaf_ref_count, b->leaf_ref_count);
    assert_int_equal(a->triangle_count, b->triangle_count);
    assert_same_array(a->nodes, b->nodes, a->node_count * sizeof *a->nodes, "nodes");
    /* a built tree drops its leaf lists and records (they are in its leaf rows and its scene) */
    const uint32_t *ra, *rb;
    const kdrt__tri *ta, *tb;
    uint32_t *ra_owned, *rb_owned;
    kdrt__tri *ta_owned, *tb_owned;
    assert_int_equal(kdrt__tree_refs(a, &ra, &ra_owned), KDRT_OK);
    assert_int_equal(kdrt__tree_refs(b, &rb, &rb_owned), KDRT_OK);
    assert_int_equal(kdrt__tree_tris(a, &ta, &ta_owned), KDRT_OK);
    assert_int_equal(kdrt__tree_tris(b, &tb, &tb_owned), KDRT_OK);
    assert_same_array(ra, rb, a->leaf_ref_count * 4, "leaf refs");
    assert_same_array(ta, tb, a->triangle_count * sizeof *ta, "triangle records");
    assert_same_array(a->leaf_rows, b->leaf_rows, a->leaf_ref_count * KDRT__ROW_FLOATS * sizeof(float), "leaf rows");
    kdrt__aligned_free(ra_owned);
    kdrt__aligned_free(rb_owned);
    kdrt__aligned_free(ta_owned);
    kdrt__aligned_free(tb_owned);
    assert_memory_equal(a->bounds_min, b->bounds_min, sizeof a->bounds_min);
    assert_memory_equal(a->bounds_max, b->bounds_max, sizeof a->bounds_max);
    kdrt_tree_stats sa = a->stats, sb = b->stats;
    assert_true(sb.build_seconds == 0.0);
    sa.build_seconds = 0.0;
    /* bytes held: what each tree keeps in memory (a loaded tree also maps its records and lists) */
    const uint64_t rows_bytes = (uint64_t)a->leaf_ref_count * KDRT__ROW_FLOATS * 4;
    assert_int_equal(sb.bytes, (uint64_t)b->node_count * 8 + (uint64_t)b->leaf_ref_count * 4 +
                                   (uint64_t)b->triangle_count * 48 + rows_bytes);
    if (!a->tris) assert_int_equal(sa.bytes, (uint64_t)a->node_count * 8 + rows_bytes);
    sa.bytes = sb.bytes;
    assert_memory_equal(&sa, &sb, sizeof sa);
    assert_true(a->options.cost_traversal == b->options.cost_traversal);
    assert_true(a->options.cost_intersect == b->options.cost_intersect);
    assert_true(a->options.empty_bonus == b->options.empty_bonus);
    assert_int_equal(a->options.max_depth, b->options.max_depth);
    assert_int_equal(a->options.min_leaf_size, b->options.min_leaf_size);
    const kdrt_scene *x = a->scene, *y = b->scene;
    assert_true(y->frozen);
    assert_int_equal(x->vertex_count, y->vertex_count);
    assert_int_equal(x->normal_count, y->normal_count);
    assert_int_equal(x->texcoord_count, y->texcoord_count);
    assert_int_equal(x->triangle_count, y->triangle_count);
    assert_same_array(x->positions, y->positions, x->vertex_count * 12, "positions");
    assert_same_array(x->normals, y->normals, x->normal_count * 12, "normals");
    assert_same_array(x->texcoords, y->texcoords, x->texcoord_count * 8, "texcoords");
    assert_same_array(x->tri_vertex, y->tri_vertex, x->triangle_count * 12, "tri_vertex");
    assert_true((x->tri_normal == NULL) == (y->tri_normal == NULL) || x->triangle_count == 0);
    assert_same_array(x->tri_normal, y->tri_normal, x->tri_normal ? x->triangle_count * 12 : 0, "tri_normal");
    assert_same_array(x->tri_texcoord, y->tri_texcoord, x->tri_texcoord ? x->triangle_count * 12 : 0, "tri_texcoord");
    assert_same_array(x->tri_material, y->tri_material, x->tri_material ? x->triangle_count * 4 : 0, "tri_material");
    assert_int_equal(x->material_count, y->material_count);
    assert_same_array(x->materials, y->materials, x->material_count * sizeof(kdrt_material), "materials");
    for (size_t i = 0; i < x->material_count; i++)
        assert_string_equal(x->material_names[i], y->material_names[i]);
    assert_int_equal(x->light_count, y->light_count);
    assert_same_array(x->lights, y->lights, x->light_count * sizeof(kdrt_light), "lights");
    uint64_t ha, hb;
    assert_int_equal(kdrt_tree_scene_hash(a, &ha), KDRT_OK);
    assert_int_equal(kdrt_tree_scene_hash(b, &hb), KDRT_OK);
    assert_true(ha == hb);
}

/* Closest and any hits of a ray set: from random points of an enlarged box towards random
 * points inside the scene's box, so most rays hit. Bit-identical results are required. */
static void assert_same_hits(const kdrt_tree *a, const kdrt_tree *b, int n)
{
    float lo[3], hi[3];
    for (int k = 0; k < 3; k++) {
        lo[k] = a->bounds_min[k];
        hi[k] = a->bounds_max[k];
        if (!(lo[k] <= hi[k])) lo[k] = -1, hi[k] = 1;
    }
    int hits = 0;
    for (int i = 0; i < n; i++) {
        kdrt_ray r;
        for (int k = 0; k < 3; k++) {
            float ext = hi[k] - lo[k] + 1e-3f;
            r.org[k] = lo[k] - ext + 3 * ext * rng_float();
            r.dir[k] = lo[k] + (hi[k] - lo[k]) * rng_float() - r.org[k];
        }
        r.tnear = 0.0f;
        r.tfar = INFINITY;
        kdrt_hit ha, hb;
        memset(&ha, 0, sizeof ha);
        memset(&hb, 0, sizeof hb);
        assert_int_equal(kdrt_tree_intersect(a, &r, &ha), KDRT_OK);
        assert_int_equal(kdrt_tree_intersect(b, &r, &hb), KDRT_OK);
        if (memcmp(&ha, &hb, sizeof ha) != 0)
            fail_msg("ray %d: built tree hits %u at %a, loaded tree %u at %a", i, ha.prim,
                     (double)ha.t, hb.prim, (double)hb.t);
        int32_t oa = -1, ob = -2;
        assert_int_equal(kdrt_tree_occluded(a, &r, &oa), KDRT_OK);
        assert_int_equal(kdrt_tree_occluded(b, &r, &ob), KDRT_OK);
        assert_int_equal(oa, ob);
        hits += ha.prim != KDRT_INVALID_ID;
    }
    if (a->triangle_count) assert_true(hits > 0);
}

static void round_trip(kdrt_scene *scene, const char *file, int rays)
{
    kdrt_tree *built = build(scene, 0);
    const char *path = tmp_path(file);
    if (kdrt_tree_save(built, path) != KDRT_OK) fail_msg("save: %s", kdrt_last_error());
    kdrt_tree *loaded = NULL;
    if (kdrt_tree_load(path, &loaded) != KDRT_OK) fail_msg("load: %s", kdrt_last_error());
    assert_same_tree(built, loaded);
    assert_same_hits(built, loaded, rays);
    /* The scene hash of the source scene detects a stale file. */
    uint64_t h_scene, h_loaded;
    assert_int_equal(kdrt_scene_hash(scene, &h_scene), KDRT_OK);
    assert_int_equal(kdrt_tree_scene_hash(loaded, &h_loaded), KDRT_OK);
    assert_true(h_scene == h_loaded);
    /* Tree and scene share the mapping and may be released in either order. */
    kdrt_scene *ls = kdrt_tree_scene(loaded);
    kdrt_scene_retain(ls);
    kdrt_tree_release(loaded);
    float v[9];
    if (ls->triangle_count) assert_int_equal(kdrt_scene_get_triangle(ls, 0, v, NULL), KDRT_OK);
    kdrt_scene_release(ls);
    kdrt_tree_release(built);
    unlink(path);
}

/* ------------------------------------------------------------------------------------------ */
/* Tests                                                                                       */
/* ------------------------------------------------------------------------------------------ */

static void test_null_arguments(void **state)
{
    (void)state;
    kdrt_tree *t = (kdrt_tree *)&t;
    assert_int_equal(kdrt_tree_save(NULL, "x.kdtree"), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_tree_load(NULL, &t), KDRT_ERR_INVALID_ARGUMENT);
    assert_null(t);
    assert_int_equal(kdrt_tree_load("x.kdtree", NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_tree_verify_file(NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_tree_file_info(NULL, 0, NULL, 0, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_tree_file_info("x", 0, NULL, 5, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_tree_file_info("x", 0x80, NULL, 0, NULL), KDRT_ERR_INVALID_ARGUMENT);
    uint64_t h;
    assert_int_equal(kdrt_tree_scene_hash(NULL, &h), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_hash(NULL, &h), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_scene *s = make_cube();
    kdrt_tree *tree = build(s, 1);
    assert_int_equal(kdrt_tree_save(tree, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_tree_save(tree, ""), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_tree_scene_hash(tree, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_hash(s, NULL), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_tree_release(tree);
    kdrt_scene_release(s);
}

static void test_io_errors(void **state)
{
    (void)state;
    kdrt_tree *t = NULL;
    assert_int_equal(kdrt_tree_load(tmp_path("missing.kdtree"), &t), KDRT_ERR_IO);
    assert_non_null(strstr(kdrt_last_error(), "missing.kdtree"));
    assert_int_equal(kdrt_tree_load(kdrt_test_tmpdir(), &t), KDRT_ERR_IO); /* a directory */
    assert_int_equal(kdrt_tree_verify_file(tmp_path("missing.kdtree")), KDRT_ERR_IO);
    write_file(tmp_path("empty.kdtree"), (const uint8_t *)"", 0);
    assert_int_equal(kdrt_tree_load(tmp_path("empty.kdtree"), &t), KDRT_ERR_FORMAT);
    assert_null(t);

    kdrt_scene *s = make_cube();
    kdrt_tree *tree = build(s, 1);
    /* Unwritable place: a missing directory. Nothing is left behind. */
    assert_int_equal(kdrt_tree_save(tree, tmp_path("no/such/dir/x.kdtree")), KDRT_ERR_IO);
    /* A failed rename (the target is a non-empty directory) removes the temporary file. */
    char *dir = tmp_path("atomic");
    mkdir(dir, 0755);
    char target[600], inner[700];
    snprintf(target, sizeof target, "%s/target.kdtree", dir);
    mkdir(target, 0755);
    snprintf(inner, sizeof inner, "%s/keep", target);
    write_file(inner, (const uint8_t *)"x", 1);
    assert_int_equal(kdrt_tree_save(tree, target), KDRT_ERR_IO);
    DIR *d = opendir(dir);
    assert_non_null(d);
    int entries = 0;
    for (struct dirent *e; (e = readdir(d));)
        if (e->d_name[0] != '.' || (strcmp(e->d_name, ".") && strcmp(e->d_name, ".."))) entries++;
    closedir(d);
    assert_int_equal(entries, 1); /* only target.kdtree/, no temporary file */
    /* Saving over an existing file replaces it completely. */
    char good[600];
    snprintf(good, sizeof good, "%s/good.kdtree", dir);
    write_file(good, (const uint8_t *)"old content", 11);
    assert_int_equal(kdrt_tree_save(tree, good), KDRT_OK);
    assert_int_equal(kdrt_tree_verify_file(good), KDRT_OK);
    kdrt_tree_release(tree);
    kdrt_scene_release(s);
}

static void test_round_trip_cube(void **state)
{
    (void)state;
    kdrt_scene *s = make_cube();
    round_trip(s, "cube.kdtree", 4000);
    kdrt_scene_release(s);
    /* An empty scene is a valid file too. */
    kdrt_scene *e = NULL;
    assert_int_equal(kdrt_scene_create(&e), KDRT_OK);
    round_trip(e, "empty-scene.kdtree", 10);
    kdrt_scene_release(e);
}

static void test_round_trip_shared_scenes(void **state)
{
    (void)state;
    static const char *names[] = {
        "cornell-box/CornellBox-Original.obj", "cornell-box/CornellBox-Water.obj", "suzanne.obj",
        "teapot.obj", "cow.obj", "spot/spot_triangulated.obj", "spot/spot_quadrangulated.obj",
        "stanford-bunny.obj", "armadillo.obj", "dragon.obj", "happy-buddha.obj",
        "sibenik/sibenik.obj", "sponza-dabrovic.obj.gz",
#ifdef KDRT_FORMAT_SLOW
        "dragon-400k.obj.gz", "showcase/showcase.obj.gz", "dragon-1600k.obj.gz",
#endif
    };
    int done = 0;
    for (size_t i = 0; i < sizeof names / sizeof *names; i++) {
        char buf[1024];
        const char *path = kdrt_test_scene_path(names[i], buf, sizeof buf);
        if (!path) continue;
        kdrt_scene *s = NULL;
        if (kdrt_scene_load(path, NULL, &s) != KDRT_OK) fail_msg("%s: %s", names[i], kdrt_last_error());
        round_trip(s, "scene.kdtree", 2000);
        kdrt_scene_release(s);
        done++;
    }
    if (!done) skip();
}

/* Same scene and options give the same bytes for 1, 2 and 4 build threads. */
static void test_deterministic_bytes(void **state)
{
    (void)state;
    char buf[1024];
    const char *obj = kdrt_test_scene_path("stanford-bunny.obj", buf, sizeof buf);
    uint8_t *first = NULL;
    size_t first_size = 0;
    const int threads[] = {1, 2, 4};
    for (int i = 0; i < 3; i++) {
        kdrt_scene *s = NULL;
        if (obj) assert_int_equal(kdrt_scene_load(obj, NULL, &s), KDRT_OK);
        else s = make_cube();
        kdrt_tree *t = build(s, threads[i]);
        const char *path = tmp_path("determinism.kdtree");
        assert_int_equal(kdrt_tree_save(t, path), KDRT_OK);
        size_t size;
        uint8_t *d = read_file(path, &size);
        assert_non_null(d);
        if (!first) {
            first = d;
            first_size = size;
        } else {
            assert_int_equal(size, first_size);
            if (memcmp(d, first, size) != 0) fail_msg("file differs with %d threads", threads[i]);
            free(d);
        }
        kdrt_tree_release(t);
        kdrt_scene_release(s);
    }
    free(first);
}

/* Saves the cube and returns its image. */
static uint8_t *cube_image(size_t *size)
{
    kdrt_scene *s = make_cube();
    kdrt_tree *t = build(s, 1);
    const char *path = tmp_path("small.kdtree");
    assert_int_equal(kdrt_tree_save(t, path), KDRT_OK);
    kdrt_tree_release(t);
    kdrt_scene_release(s);
    uint8_t *d = read_file(path, size);
    assert_non_null(d);
    kdrt__file_view v;
    assert_int_equal(kdrt__file_check(d, *size, "small.kdtree", &v), KDRT_OK);
    return d;
}

static void test_truncation(void **state)
{
    (void)state;
    size_t size;
    uint8_t *d = cube_image(&size);
    kdrt__file_view v;
    for (size_t n = 0; n < size; n++) {
        uint8_t *copy = malloc(n ? n : 1); /* exact size, so reads past the end would be caught by ASan */
        memcpy(copy, d, n);
        kdrt_status st = kdrt__file_check(copy, n, "t", &v);
        if (st == KDRT_OK) fail_msg("truncated to %zu of %zu bytes: accepted", n, size);
        assert_true(st == KDRT_ERR_FORMAT || st == KDRT_ERR_CHECKSUM);
        free(copy);
    }
    /* and through the file system for a few lengths */
    const size_t lens[] = {0, 1, 63, 64, size / 2, size - 1};
    for (size_t i = 0; i < sizeof lens / sizeof *lens; i++) {
        const char *p = tmp_path("truncated.kdtree");
        write_file(p, d, lens[i]);
        kdrt_tree *t = NULL;
        assert_int_equal(kdrt_tree_load(p, &t), KDRT_ERR_FORMAT);
        assert_null(t);
    }
    free(d);
}

static void test_bit_flips(void **state)
{
    (void)state;
    size_t size;
    uint8_t *d = cube_image(&size);
    kdrt__file_view v;
    size_t rejected[3] = {0, 0, 0};
    for (size_t bit = 0; bit < 8 * size; bit++) {
        d[bit / 8] ^= (uint8_t)(1u << (bit % 8));
        kdrt_status st = kdrt__file_check(d, size, "f", &v);
        d[bit / 8] ^= (uint8_t)(1u << (bit % 8));
        if (st == KDRT_OK) fail_msg("bit %zu (byte %zu) flipped: accepted", bit, bit / 8);
        if (st == KDRT_ERR_FORMAT) rejected[0]++;
        else if (st == KDRT_ERR_CHECKSUM) rejected[1]++;
        else if (st == KDRT_ERR_VERSION) rejected[2]++;
        else fail_msg("bit %zu: unexpected status %s", bit, kdrt_status_name(st));
    }
    print_message("%zu bits: %zu FORMAT, %zu CHECKSUM, %zu VERSION\n", 8 * size, rejected[0],
                  rejected[1], rejected[2]);
    assert_int_equal(kdrt__file_check(d, size, "f", &v), KDRT_OK);
    free(d);
}

/* tests/golden/MANIFEST: "file status rule" lines; every file must give its status. */
static void test_golden_files(void **state)
{
    (void)state;
    char path[1024];
    FILE *m = fopen(kdrt_test_source_path("tests/golden/MANIFEST", path, sizeof path), "r");
    assert_non_null(m);
    char line[1024];
    int checked = 0, valid = 0;
    while (fgets(line, sizeof line, m)) {
        char file[256], status[64];
        if (line[0] == '#' || sscanf(line, "%255s %63s", file, status) != 2) continue;
        char rel[512], full[1024];
        snprintf(rel, sizeof rel, "tests/golden/%s", file);
        kdrt_test_source_path(rel, full, sizeof full);
        kdrt_tree *t = NULL;
        kdrt_status st = kdrt_tree_load(full, &t);
        if (strcmp(kdrt_status_name(st), status) != 0)
            fail_msg("%s: expected %s, got %s (%s)", file, status, kdrt_status_name(st), kdrt_last_error());
        assert_int_equal(kdrt_tree_verify_file(full), st);
        if (st == KDRT_OK) {
            assert_non_null(t);
            valid++;
            uint64_t h;
            assert_int_equal(kdrt_tree_scene_hash(t, &h), KDRT_OK);
        } else {
            assert_null(t);
        }
        kdrt_tree_release(t);
        checked++;
    }
    fclose(m);
    assert_true(checked >= 40);
    assert_true(valid >= 3);
}

/* Leaves whose lists share entries (allowed by the format, never written by the builder) trace
 * as the same leaves with separate lists, and a re-saved copy has separate lists. */
static void test_shared_leaf_lists(void **state)
{
    (void)state;
    char a[1024], b[1024];
    kdrt_tree *separate = NULL, *shared = NULL, *again = NULL;
    assert_int_equal(kdrt_tree_load(kdrt_test_source_path("tests/golden/hand-tree.kdtree", a, sizeof a), &separate),
                     KDRT_OK);
    assert_int_equal(kdrt_tree_load(kdrt_test_source_path("tests/golden/leaf-lists-shared.kdtree", b, sizeof b), &shared),
                     KDRT_OK);
    assert_null(separate->nodes_owned);
    assert_non_null(shared->nodes_owned);   /* its own nodes, lists one after the other */
    assert_int_equal(shared->leaf_ref_count, 24);
    assert_int_equal(shared->stats.triangle_refs, 24);
    assert_same_hits(separate, shared, 4000);
    const char *path = tmp_path("shared-resaved.kdtree");
    if (kdrt_tree_save(shared, path) != KDRT_OK) fail_msg("save: %s", kdrt_last_error());
    assert_int_equal(kdrt_tree_load(path, &again), KDRT_OK);
    assert_null(again->nodes_owned);
    /* the hand-made file's stats beyond the counts are the cube's; compare the tree itself */
    assert_int_equal(again->node_count, separate->node_count);
    assert_int_equal(again->leaf_ref_count, separate->leaf_ref_count);
    assert_memory_equal(again->nodes, separate->nodes, separate->node_count * sizeof *separate->nodes);
    assert_memory_equal(again->leaf_refs, separate->leaf_refs, separate->leaf_ref_count * 4);
    assert_memory_equal(again->leaf_rows, separate->leaf_rows, separate->leaf_ref_count * KDRT__ROW_FLOATS * 4);
    assert_same_hits(separate, again, 4000);
    kdrt_tree_release(again);
    kdrt_tree_release(shared);
    kdrt_tree_release(separate);
    unlink(path);
}

/* The committed cube.kdtree holds exactly the scene make_cube() builds: the scene hash, the
 * section layout and the vertex data are fixed by the spec, not by this build of the library. */
static void test_golden_cube_scene_hash(void **state)
{
    (void)state;
    char full[1024];
    kdrt_test_source_path("tests/golden/cube.kdtree", full, sizeof full);
    kdrt_tree *t = NULL;
    if (kdrt_tree_load(full, &t) != KDRT_OK) fail_msg("%s", kdrt_last_error());
    kdrt_scene *s = make_cube();
    uint64_t a, b;
    assert_int_equal(kdrt_scene_hash(s, &a), KDRT_OK);
    assert_int_equal(kdrt_tree_scene_hash(t, &b), KDRT_OK);
    assert_true(a == b);
    kdrt_tree *fresh = build(s, 1);
    assert_same_hits(fresh, t, 2000);
    kdrt_tree_release(fresh);
    kdrt_tree_release(t);
    kdrt_scene_release(s);
}

static void test_file_info(void **state)
{
    (void)state;
    kdrt_scene *s = make_cube();
    kdrt_tree *t = build(s, 1);
    const char *path = tmp_path("info.kdtree");
    assert_int_equal(kdrt_tree_save(t, path), KDRT_OK);
    size_t needed = 0;
    assert_int_equal(kdrt_tree_file_info(path, 0, NULL, 0, &needed), KDRT_OK);
    assert_true(needed > 100);
    char *buf = malloc(needed);
    size_t again = 0;
    assert_int_equal(kdrt_tree_file_info(path, 0, buf, needed, &again), KDRT_OK);
    assert_int_equal(again, needed);
    assert_int_equal(strlen(buf) + 1, needed);
    assert_non_null(strstr(buf, "12 triangles"));
    assert_non_null(strstr(buf, "nodes"));
    char small[16];
    assert_int_equal(kdrt_tree_file_info(path, 0, small, sizeof small, &again), KDRT_OK);
    assert_int_equal(strlen(small), sizeof small - 1);
    assert_memory_equal(small, buf, sizeof small - 1);
    free(buf);
    assert_int_equal(kdrt_tree_file_info(path, KDRT_FILE_INFO_JSON, NULL, 0, &needed), KDRT_OK);
    buf = malloc(needed);
    assert_int_equal(kdrt_tree_file_info(path, KDRT_FILE_INFO_JSON, buf, needed, NULL), KDRT_OK);
    assert_true(buf[0] == '{');
    assert_non_null(strstr(buf, "\"triangles\": 12"));
    free(buf);
    kdrt_tree_release(t);
    kdrt_scene_release(s);
}

/* A changed scene gives a different hash: that is how a stale file is detected. */
static void test_scene_hash_changes(void **state)
{
    (void)state;
    kdrt_scene *a = make_cube(), *b = make_cube();
    uint64_t ha, hb;
    assert_int_equal(kdrt_scene_hash(a, &ha), KDRT_OK);
    assert_int_equal(kdrt_scene_hash(b, &hb), KDRT_OK);
    assert_true(ha == hb);
    kdrt_material m;
    assert_int_equal(kdrt_scene_get_material(b, 0, &m), KDRT_OK);
    m.diffuse[1] = 0.5f;
    assert_int_equal(kdrt_scene_set_material(b, 0, &m), KDRT_OK);
    assert_int_equal(kdrt_scene_hash(b, &hb), KDRT_OK);
    assert_true(ha != hb);
    kdrt_scene_release(a);
    kdrt_scene_release(b);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_null_arguments),
        cmocka_unit_test(test_io_errors),
        cmocka_unit_test(test_round_trip_cube),
        cmocka_unit_test(test_file_info),
        cmocka_unit_test(test_scene_hash_changes),
        cmocka_unit_test(test_truncation),
        cmocka_unit_test(test_bit_flips),
        cmocka_unit_test(test_golden_files),
        cmocka_unit_test(test_shared_leaf_lists),
        cmocka_unit_test(test_golden_cube_scene_hash),
        cmocka_unit_test(test_deterministic_bytes),
        cmocka_unit_test(test_round_trip_shared_scenes),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
