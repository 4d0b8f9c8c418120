/* fuzz_obj.c - libFuzzer target for the OBJ reader (lib/io/obj.c, text.c; mtl.c through mtllib).
 *
 * Each input is written as in.obj into a private folder that also holds lib.mtl (materials a, b),
 * so mtllib/usemtl resolve as they do for users. The reader runs with an 8 KiB line limit, which
 * inputs of up to 16 KiB (-max_len in scripts/fuzz.sh) can exceed, so the "line longer than" path
 * is reached (the default, 256 MiB, is tested by test_badinput). A scene that loads is checked for consistency and, when small (<= 32 triangles), built into a
 * tree and queried, so that whatever the reader accepts is safe for the builder too. */
#include "io/obj.h"

#include "fuzz_util.h"

static char obj_path[512];

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    fuzz_make_dir("obj");
    char p[512];
    static const char mtl[] = "newmtl a\nKd 1 0 0\nKs 0.5 0.5 0.5\nillum 3\n"
                              "newmtl b\nKd 0 1 0\nd 0.5\nNi 1.5\nillum 7\n";
    fuzz_path(p, sizeof p, "lib.mtl");
    fuzz_write(p, mtl, sizeof mtl - 1);
    fuzz_remember("lib.mtl");
    fuzz_path(obj_path, sizeof obj_path, "in.obj");
    fuzz_remember("in.obj");
    return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fuzz_write(obj_path, data, size);
    size_t warned = 0;
    kdrt_load_options o;
    kdrt_load_options_init(&o);
    o.warning = fuzz_warning;
    o.warning_user = &warned;
    if (size && (data[0] & 0x80)) o.flags = KDRT_LOAD_IGNORE_NORMALS | KDRT_LOAD_IGNORE_TEXCOORDS;
    kdrt_scene *scene = NULL;
    kdrt_status st = kdrt__obj_load_limited(obj_path, &o, (size_t)8 << 10, &scene);
    static const kdrt_status allowed[] = {KDRT_ERR_PARSE, KDRT_ERR_LIMIT, KDRT_ERR_IO};
    fuzz_check_status(st, allowed, 3);
    if (st) {
        if (scene) abort(); /* out must be NULL on failure */
        return 0;
    }
    kdrt_scene_info info;
    if (kdrt_scene_get_info(scene, &info) != KDRT_OK) abort();
    const float *pos;
    const uint32_t *idx;
    if (kdrt_scene_get_arrays(scene, &pos, &idx) != KDRT_OK) abort();
    for (uint64_t i = 0; i < 3 * info.triangle_count; i++) {
        if (idx[i] >= info.vertex_count) abort();
    }
    for (uint64_t i = 0; i < 3 * info.vertex_count; i++) {
        if (!isfinite(pos[i])) abort();
    }
    for (uint64_t i = 0; i < info.triangle_count; i++) {
        uint32_t m;
        float v[9];
        if (kdrt_scene_get_triangle(scene, i, v, &m) != KDRT_OK) abort();
        if (m != KDRT_INVALID_ID && m >= info.material_count) abort();
    }
    uint64_t hash;
    if (kdrt_scene_hash(scene, &hash) != KDRT_OK) abort();
    if (info.triangle_count > 0 && info.triangle_count <= 32) {
        kdrt_build_options bo;
        kdrt_build_options_init(&bo);
        bo.threads = 1;
        kdrt_tree *tree = NULL;
        if (kdrt_tree_build(scene, &bo, &tree) != KDRT_OK) {
            fprintf(stderr, "fuzz: build of a loaded scene failed: %s\n", kdrt_last_error());
            abort();
        }
        fuzz_query(tree);
        kdrt_tree_release(tree);
    }
    kdrt_scene_release(scene);
    return 0;
}
