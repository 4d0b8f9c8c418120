/* use_kdrt.c - a user's program built against an installed libkdrt (compiled as C and C++). */
#include <kdrt.h>
#include <stdio.h>
#include <string.h>

int main(void)
{
    kdrt_scene *scene = NULL;
    const float positions[12] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
    const uint32_t indices[6] = {0, 1, 2, 0, 2, 3};
    if (kdrt_scene_create(&scene) != KDRT_OK) return 1;
    if (kdrt_scene_add_mesh(scene, positions, 4, indices, 2, NULL, NULL, KDRT_INVALID_ID, NULL) != KDRT_OK) {
        fprintf(stderr, "%s\n", kdrt_last_error());
        return 1;
    }
    kdrt_scene_info info;
    kdrt_scene_get_info(scene, &info);
    kdrt_scene_release(scene);
    if (info.triangle_count != 2) return 1;
    if (strcmp(kdrt_version_string(), "") == 0) return 1;
    printf("installed libkdrt %s: %llu triangles\n", kdrt_version_string(),
           (unsigned long long)info.triangle_count);
    return 0;
}
