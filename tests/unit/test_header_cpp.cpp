// test_header_cpp.cpp - the public header compiles as C++ (and links against the C library).
#include "kdrt.h"

#include <cstdio>
#include <cstring>

static_assert(sizeof(kdrt_ray) == 32, "kdrt_ray is 32 bytes");
static_assert(sizeof(kdrt_hit) == 16, "kdrt_hit is 16 bytes");

int main()
{
    if (std::strcmp(kdrt_status_name(KDRT_ERR_PARSE), "KDRT_ERR_PARSE") != 0) return 1;
    kdrt_scene *scene = nullptr;
    if (kdrt_scene_create(&scene) != KDRT_OK || scene == nullptr) return 1;
    const float positions[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    const uint32_t indices[3] = {0, 1, 2};
    if (kdrt_scene_add_mesh(scene, positions, 3, indices, 1, nullptr, nullptr, KDRT_INVALID_ID, nullptr) != KDRT_OK)
        return 1;
    kdrt_scene_info info;
    if (kdrt_scene_get_info(scene, &info) != KDRT_OK || info.triangle_count != 1) return 1;
    kdrt_scene_release(scene);
    std::printf("C++ header test: ok (libkdrt %s)\n", kdrt_version_string());
    return 0;
}
