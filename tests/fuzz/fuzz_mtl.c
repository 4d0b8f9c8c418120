/* fuzz_mtl.c - libFuzzer target for the MTL reader (lib/io/mtl.c).
 *
 * A fixed in.obj in a private folder names the material library m.mtl and uses materials a, b
 * and c on three triangles; each input becomes m.mtl. A scene that loads must hold only finite
 * material parameters (kdrt_material's contract) and is rendered at 4x4 pixels, so that whatever
 * the reader accepts is also safe to shade. */
#include "fuzz_util.h"

static char obj_path[512], mtl_path[512];
static kdrt_camera *camera;

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    fuzz_make_dir("mtl");
    static const char obj[] = "mtllib m.mtl\n"
                              "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nv 0 0 -1\nv 1 0 -1\n"
                              "usemtl a\nf 1 2 3\nusemtl b\nf 2 4 3\nusemtl c\nf 1 5 6 2\n";
    fuzz_path(obj_path, sizeof obj_path, "in.obj");
    fuzz_write(obj_path, obj, sizeof obj - 1);
    fuzz_remember("in.obj");
    fuzz_path(mtl_path, sizeof mtl_path, "m.mtl");
    fuzz_remember("m.mtl");
    const float eye[3] = {0.5f, 0.5f, 2}, at[3] = {0.5f, 0.5f, 0}, up[3] = {0, 1, 0};
    if (kdrt_camera_create(eye, at, up, 60, 4, 4, &camera) != KDRT_OK) abort();
    return 0;
}

static void check_finite(const float *x, size_t n, const char *what)
{
    for (size_t i = 0; i < n; i++)
        if (!isfinite(x[i])) {
            fprintf(stderr, "fuzz: non-finite %s in a loaded material\n", what);
            abort();
        }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fuzz_write(mtl_path, data, size);
    size_t warned = 0;
    kdrt_load_options o;
    kdrt_load_options_init(&o);
    o.warning = fuzz_warning;
    o.warning_user = &warned;
    kdrt_scene *scene = NULL;
    kdrt_status st = kdrt_scene_load(obj_path, &o, &scene);
    static const kdrt_status allowed[] = {KDRT_ERR_PARSE, KDRT_ERR_LIMIT, KDRT_ERR_IO};
    fuzz_check_status(st, allowed, 3);
    if (st) {
        if (scene) abort();
        return 0;
    }
    kdrt_scene_info info;
    if (kdrt_scene_get_info(scene, &info) != KDRT_OK) abort();
    for (uint32_t i = 0; i < info.material_count; i++) {
        kdrt_material m;
        if (kdrt_scene_get_material(scene, i, &m) != KDRT_OK) abort();
        if (!kdrt_scene_material_name(scene, i)) abort();
        check_finite(&m.ambient[0], 15, "colour");
        check_finite(&m.shininess, 4, "scalar");
    }
    if (kdrt_scene_material_name(scene, info.material_count)) abort();
    kdrt_tree *tree = NULL;
    kdrt_build_options bo;
    kdrt_build_options_init(&bo);
    bo.threads = 1;
    if (kdrt_tree_build(scene, &bo, &tree) != KDRT_OK) abort();
    kdrt_render_options ro;
    kdrt_render_options_init(&ro);
    ro.threads = 1;
    ro.area_light_samples = 4;
    float rgb[4 * 4 * 3];
    st = kdrt_render(tree, camera, &ro, rgb, NULL);
    if (st != KDRT_OK) {
        fprintf(stderr, "fuzz: render failed: %s\n", kdrt_last_error());
        abort();
    }
    kdrt_tree_release(tree);
    kdrt_scene_release(scene);
    return 0;
}
