/* kdtree_file.h - the .kdtree file: writer, verifying memory-mapped reader (spec/kdtree-format.md).
 *
 * The public entry points (kdrt_tree_save, kdrt_tree_load, ...) live in kdtree_file.c; this
 * header exposes the in-memory checker to the unit and fuzz tests, so that corrupted images can
 * be checked without touching the file system. */
#ifndef KDRT_IO_KDTREE_FILE_H
#define KDRT_IO_KDTREE_FILE_H

#include "kdtree/kdtree.h"

#define KDRT__FILE_MAGIC "\x89KDT\r\n\x1a\n"
#define KDRT__FILE_MAJOR 1u
#define KDRT__FILE_MINOR 0u
#define KDRT__FILE_HEADER_SIZE 64u
#define KDRT__FILE_ENTRY_SIZE 32u
#define KDRT__FILE_ALIGN 64u
#define KDRT__FILE_MAX_SECTIONS 1024u
/* Deepest leaf a reader accepts (root = depth 0): the traversal keeps a fixed stack of this many
 * entries, so a file must not be able to overflow it. */
#define KDRT__FILE_MAX_DEPTH 64u

/* Section types, spec section "Section types". */
enum {
    KDRT__SEC_PARAMS = 1,
    KDRT__SEC_STATS = 2,
    KDRT__SEC_BOUNDS = 3,
    KDRT__SEC_SCENE_HASH = 4,
    KDRT__SEC_VERTICES = 5,
    KDRT__SEC_NORMALS = 6,
    KDRT__SEC_TEXCOORDS = 7,
    KDRT__SEC_TRI_VERTEX = 8,
    KDRT__SEC_TRI_NORMAL = 9,
    KDRT__SEC_TRI_TEXCOORD = 10,
    KDRT__SEC_TRI_MATERIAL = 11,
    KDRT__SEC_TRI_DATA = 12,
    KDRT__SEC_MATERIALS = 13,
    KDRT__SEC_MATERIAL_NAMES = 14,
    KDRT__SEC_LIGHTS = 15,
    KDRT__SEC_NODES = 16,
    KDRT__SEC_LEAF_REFS = 17,
    KDRT__SEC_LAST = 17
};

/* A checked file image: pointers into the image for every known section. */
typedef struct kdrt__file_view {
    const uint8_t *data;
    size_t size;
    uint16_t major, minor;
    uint32_t flags;
    uint32_t section_count;
    uint32_t unknown_sections;              /* skipped (newer minor) */
    const uint8_t *sec[KDRT__SEC_LAST + 1]; /* NULL when absent */
    uint64_t sec_offset[KDRT__SEC_LAST + 1];
    uint64_t sec_size[KDRT__SEC_LAST + 1];
    uint64_t sec_checksum[KDRT__SEC_LAST + 1];
    uint64_t vertex_count, normal_count, texcoord_count, triangle_count;
    uint64_t material_count, light_count, node_count, leaf_ref_count;
    uint32_t tri_layout;
    uint64_t scene_hash;
    uint32_t leaf_depth_max;                /* measured while checking the nodes */
} kdrt__file_view;

/* Every check of the spec on an image of `size` bytes; `name` prefixes messages. */
kdrt_status kdrt__file_check(const uint8_t *data, size_t size, const char *name, kdrt__file_view *view);

/* Name of a section type ("nodes"), or NULL when unknown. */
const char *kdrt__file_section_name(uint32_t type);

/* The scene hash of spec section "Scene hash" (geometry and materials, not lights). */
uint64_t kdrt__scene_hash(const kdrt_scene *scene);

#endif
