/* kdtree_file.c - the .kdtree file: atomic writer, verifying memory-mapped reader, file info.
 *
 * The format is specified in spec/kdtree-format.md; section and rule names below follow it. The
 * reader trusts nothing in the file: every offset, count and index is checked before a pointer is
 * formed from it, so a damaged or hostile file yields a status, never a crash or a tree that
 * later reads out of bounds. Arrays are used in place in the read-only mapping (no copy); only
 * materials and lights, which the scene keeps mutable on the heap, are copied. */
#include "io/kdtree_file.h"
#include "kdtree/triangle.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>
#include <xxhash.h>

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#  define KDRT__HOST_LE 0
#else
#  define KDRT__HOST_LE 1
#endif

/* Record sizes of the fixed-size sections (spec, "Section types"). */
#define PARAMS_SIZE 32u
#define STATS_SIZE 80u
#define BOUNDS_SIZE 32u
#define HASH_SIZE 16u
#define MATERIAL_RECORD 96u
#define LIGHT_RECORD 96u

typedef char kdrt__assert_node[sizeof(kdrt__node) == 8 ? 1 : -1];
typedef char kdrt__assert_tri[sizeof(kdrt__tri) == 48 ? 1 : -1];
typedef char kdrt__assert_material[sizeof(kdrt_material) == 80 ? 1 : -1];
typedef char kdrt__assert_light[sizeof(kdrt_light) == 92 ? 1 : -1];

static const struct {
    const char *name;
    uint32_t record;   /* size of one record; 0 = fixed-size section (see fixed), 1 = byte blob */
    uint32_t fixed;    /* exact size of a fixed-size section */
    bool required;
} section_info[KDRT__SEC_LAST + 1] = {
    [KDRT__SEC_PARAMS] = {"params", 0, PARAMS_SIZE, true},
    [KDRT__SEC_STATS] = {"stats", 0, STATS_SIZE, true},
    [KDRT__SEC_BOUNDS] = {"bounds", 0, BOUNDS_SIZE, true},
    [KDRT__SEC_SCENE_HASH] = {"scene_hash", 0, HASH_SIZE, true},
    [KDRT__SEC_VERTICES] = {"vertices", 12, 0, true},
    [KDRT__SEC_NORMALS] = {"normals", 12, 0, false},
    [KDRT__SEC_TEXCOORDS] = {"texcoords", 8, 0, false},
    [KDRT__SEC_TRI_VERTEX] = {"tri_vertex", 12, 0, true},
    [KDRT__SEC_TRI_NORMAL] = {"tri_normal", 12, 0, false},
    [KDRT__SEC_TRI_TEXCOORD] = {"tri_texcoord", 12, 0, false},
    [KDRT__SEC_TRI_MATERIAL] = {"tri_material", 4, 0, false},
    [KDRT__SEC_TRI_DATA] = {"tri_data", 48, 0, true},
    [KDRT__SEC_MATERIALS] = {"materials", MATERIAL_RECORD, 0, true},
    [KDRT__SEC_MATERIAL_NAMES] = {"material_names", 1, 0, true},
    [KDRT__SEC_LIGHTS] = {"lights", LIGHT_RECORD, 0, true},
    [KDRT__SEC_NODES] = {"nodes", 8, 0, true},
    [KDRT__SEC_LEAF_REFS] = {"leaf_refs", 4, 0, true},
};

const char *kdrt__file_section_name(uint32_t type)
{
    return type >= 1 && type <= KDRT__SEC_LAST ? section_info[type].name : NULL;
}

/* Little-endian field access. The library only runs on little-endian hosts (checked at the
 * public entry points), where a memcpy is the identity; memcpy also avoids unaligned loads. */
static uint16_t rd16(const uint8_t *p) { uint16_t x; memcpy(&x, p, 2); return x; }
static uint32_t rd32(const uint8_t *p) { uint32_t x; memcpy(&x, p, 4); return x; }
static uint64_t rd64(const uint8_t *p) { uint64_t x; memcpy(&x, p, 8); return x; }
static float rdf32(const uint8_t *p) { float x; memcpy(&x, p, 4); return x; }
static double rdf64(const uint8_t *p) { double x; memcpy(&x, p, 8); return x; }
static void wr16(uint8_t *p, uint16_t x) { memcpy(p, &x, 2); }
static void wr32(uint8_t *p, uint32_t x) { memcpy(p, &x, 4); }
static void wr64(uint8_t *p, uint64_t x) { memcpy(p, &x, 8); }
static void wrf64(uint8_t *p, double x) { memcpy(p, &x, 8); }

static uint64_t align_up(uint64_t x) { return (x + KDRT__FILE_ALIGN - 1) & ~(uint64_t)(KDRT__FILE_ALIGN - 1); }

static bool all_zero(const uint8_t *p, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (p[i]) return false;
    return true;
}

/* First non-finite float of n, or n. */
static size_t first_non_finite(const float *x, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (!isfinite(x[i])) return i;
    return n;
}

/* ------------------------------------------------------------------------------------------ */
/* Records shared by the writer, the reader and the scene hash                                 */
/* ------------------------------------------------------------------------------------------ */

static void material_record(uint8_t rec[MATERIAL_RECORD], const kdrt_material *m,
                            uint32_t name_offset, uint32_t name_length)
{
    memset(rec, 0, MATERIAL_RECORD);
    memcpy(rec, m, sizeof *m); /* 19 floats + int32, no padding (asserted above) */
    wr32(rec + 80, name_offset);
    wr32(rec + 84, name_length);
}

static void light_record(uint8_t rec[LIGHT_RECORD], const kdrt_light *l)
{
    memset(rec, 0, LIGHT_RECORD);
    memcpy(rec, l, sizeof *l);
}

/* ------------------------------------------------------------------------------------------ */
/* Scene hash (spec, "Scene hash")                                                             */
/* ------------------------------------------------------------------------------------------ */

/* The hashed scene sections, in this order. */
static const uint32_t hashed_sections[] = {
    KDRT__SEC_VERTICES, KDRT__SEC_NORMALS, KDRT__SEC_TEXCOORDS,
    KDRT__SEC_TRI_VERTEX, KDRT__SEC_TRI_NORMAL, KDRT__SEC_TRI_TEXCOORD, KDRT__SEC_TRI_MATERIAL,
    KDRT__SEC_MATERIALS, KDRT__SEC_MATERIAL_NAMES,
};

static void hash_section_head(XXH3_state_t *st, uint32_t type, bool present, uint64_t size)
{
    uint8_t head[16];
    wr32(head, type);
    wr32(head + 4, present ? 1u : 0u);
    wr64(head + 8, present ? size : 0);
    XXH3_64bits_update(st, head, sizeof head);
}

/* Scene sections as the writer lays them out: optional arrays are present only when the scene
 * has them and they are not empty. */
typedef struct scene_arrays {
    const void *data[KDRT__SEC_LAST + 1];
    uint64_t size[KDRT__SEC_LAST + 1];
    bool present[KDRT__SEC_LAST + 1];
} scene_arrays;

static void scene_geometry_arrays(const kdrt_scene *s, scene_arrays *a)
{
    memset(a, 0, sizeof *a);
    size_t n = s->triangle_count;
#define PUT(type, ptr, bytes, always)                                                          \
    do {                                                                                       \
        a->data[type] = (ptr);                                                                 \
        a->size[type] = (bytes);                                                               \
        a->present[type] = (always) || ((ptr) != NULL && (bytes) > 0);                         \
    } while (0)
    PUT(KDRT__SEC_VERTICES, s->positions, (uint64_t)s->vertex_count * 12, true);
    PUT(KDRT__SEC_NORMALS, s->normals, (uint64_t)s->normal_count * 12, false);
    PUT(KDRT__SEC_TEXCOORDS, s->texcoords, (uint64_t)s->texcoord_count * 8, false);
    PUT(KDRT__SEC_TRI_VERTEX, s->tri_vertex, (uint64_t)n * 12, true);
    PUT(KDRT__SEC_TRI_NORMAL, s->tri_normal, (uint64_t)n * 12, false);
    PUT(KDRT__SEC_TRI_TEXCOORD, s->tri_texcoord, (uint64_t)n * 12, false);
    PUT(KDRT__SEC_TRI_MATERIAL, s->tri_material, (uint64_t)n * 4, false);
#undef PUT
}

uint64_t kdrt__scene_hash(const kdrt_scene *s)
{
    XXH3_state_t *st = XXH3_createState();
    if (!st) return 0;
    XXH3_64bits_reset(st);
    scene_arrays a;
    scene_geometry_arrays(s, &a);
    for (size_t i = 0; i < 7; i++) {
        uint32_t t = hashed_sections[i];
        hash_section_head(st, t, a.present[t], a.size[t]);
        if (a.present[t] && a.size[t]) XXH3_64bits_update(st, a.data[t], (size_t)a.size[t]);
    }
    uint64_t names_size = 0;
    for (size_t i = 0; i < s->material_count; i++) names_size += strlen(s->material_names[i]) + 1;
    hash_section_head(st, KDRT__SEC_MATERIALS, true, (uint64_t)s->material_count * MATERIAL_RECORD);
    uint64_t name_offset = 0;
    for (size_t i = 0; i < s->material_count; i++) {
        uint8_t rec[MATERIAL_RECORD];
        uint32_t len = (uint32_t)strlen(s->material_names[i]);
        material_record(rec, &s->materials[i], (uint32_t)name_offset, len);
        XXH3_64bits_update(st, rec, sizeof rec);
        name_offset += len + 1;
    }
    hash_section_head(st, KDRT__SEC_MATERIAL_NAMES, true, names_size);
    for (size_t i = 0; i < s->material_count; i++)
        XXH3_64bits_update(st, s->material_names[i], strlen(s->material_names[i]) + 1);
    uint64_t h = XXH3_64bits_digest(st);
    XXH3_freeState(st);
    return h;
}

/* The same hash over the sections of a checked file image. */
static uint64_t view_scene_hash(const kdrt__file_view *v)
{
    XXH3_state_t *st = XXH3_createState();
    if (!st) return 0;
    XXH3_64bits_reset(st);
    for (size_t i = 0; i < sizeof hashed_sections / sizeof *hashed_sections; i++) {
        uint32_t t = hashed_sections[i];
        bool present = v->sec[t] != NULL;
        hash_section_head(st, t, present, v->sec_size[t]);
        if (present && v->sec_size[t]) XXH3_64bits_update(st, v->sec[t], (size_t)v->sec_size[t]);
    }
    uint64_t h = XXH3_64bits_digest(st);
    XXH3_freeState(st);
    return h;
}

/* ------------------------------------------------------------------------------------------ */
/* Checking a file image (spec, "Reader requirements", in that order)                          */
/* ------------------------------------------------------------------------------------------ */

#define FORMAT(...) kdrt__fail(KDRT_ERR_FORMAT, __VA_ARGS__)
#define ULL(x) ((unsigned long long)(x))

static uint64_t header_checksum(const uint8_t *d, size_t table_bytes)
{
    /* Header bytes 0..55, then the section table, chained through the seed. */
    return XXH3_64bits_withSeed(d + KDRT__FILE_HEADER_SIZE, table_bytes, XXH3_64bits(d, 56));
}

static kdrt_status check_header_and_table(const uint8_t *d, size_t size, const char *name,
                                          kdrt__file_view *v)
{
    if (size < KDRT__FILE_HEADER_SIZE)
        return FORMAT("%s: file too small (%zu bytes) for the %u-byte header", name, size,
                      KDRT__FILE_HEADER_SIZE);
    if (memcmp(d, KDRT__FILE_MAGIC, 8) != 0) {
        if (d[1] == 'K' && d[2] == 'D' && d[3] == 'T')
            return FORMAT("%s: damaged magic number (was the file sent through a 7-bit or "
                          "text-mode transfer?)", name);
        return FORMAT("%s: not a .kdtree file (bad magic number)", name);
    }
    v->major = rd16(d + 8);
    v->minor = rd16(d + 10);
    if (v->major != KDRT__FILE_MAJOR)
        return kdrt__fail(KDRT_ERR_VERSION, "%s: format version %u.%u; this library reads %u.x",
                          name, v->major, v->minor, KDRT__FILE_MAJOR);
    uint32_t header_size = rd32(d + 12);
    if (header_size != KDRT__FILE_HEADER_SIZE)
        return FORMAT("%s: header size %u, must be %u", name, header_size, KDRT__FILE_HEADER_SIZE);
    v->flags = rd32(d + 16);
    v->section_count = rd32(d + 20);
    uint64_t table_offset = rd64(d + 24);
    uint64_t file_size = rd64(d + 32);
    if (table_offset != KDRT__FILE_HEADER_SIZE)
        return FORMAT("%s: section table offset %llu, must be %u", name, ULL(table_offset),
                      KDRT__FILE_HEADER_SIZE);
    if (v->section_count == 0 || v->section_count > KDRT__FILE_MAX_SECTIONS)
        return FORMAT("%s: section count %u outside [1, %u]", name, v->section_count,
                      KDRT__FILE_MAX_SECTIONS);
    uint64_t table_bytes = (uint64_t)v->section_count * KDRT__FILE_ENTRY_SIZE;
    if (table_offset + table_bytes > size)
        return FORMAT("%s: section table (%u entries, %llu bytes at offset %llu) beyond file size %zu",
                      name, v->section_count, ULL(table_bytes), ULL(table_offset), size);
    uint64_t stored = rd64(d + 56), computed = header_checksum(d, (size_t)table_bytes);
    if (stored != computed)
        return kdrt__fail(KDRT_ERR_CHECKSUM,
                          "%s: header checksum mismatch (stored %016llx, computed %016llx)", name,
                          ULL(stored), ULL(computed));
    if (file_size != size)
        return FORMAT("%s: header says the file has %llu bytes, it has %zu (truncated or extended)",
                      name, ULL(file_size), size);
    if (!all_zero(d + 40, 16)) return FORMAT("%s: reserved header bytes 40..55 are not zero", name);
    /* Bits 0..15 can only be given a meaning by a new major version; bits 16..31 by a minor
     * version, as optional features an older reader may ignore. */
    if (v->flags & 0xffffu)
        return FORMAT("%s: unknown required header flags 0x%04x", name, (unsigned)(v->flags & 0xffffu));
    if ((v->flags >> 16) && v->minor <= KDRT__FILE_MINOR)
        return FORMAT("%s: reserved header flags 0x%08x set in a version %u.%u file", name,
                      (unsigned)v->flags, v->major, v->minor);

    uint64_t prev_end = table_offset + table_bytes;
    uint32_t prev_type = 0;
    for (uint32_t i = 0; i < v->section_count; i++) {
        const uint8_t *e = d + table_offset + (uint64_t)i * KDRT__FILE_ENTRY_SIZE;
        uint32_t type = rd32(e), align = rd32(e + 4);
        uint64_t off = rd64(e + 8), sz = rd64(e + 16), cks = rd64(e + 24);
        const char *sname = kdrt__file_section_name(type);
        char unknown[32];
        if (!sname) {
            snprintf(unknown, sizeof unknown, "type %u", (unsigned)type);
            sname = unknown;
        }
        if (align != KDRT__FILE_ALIGN)
            return FORMAT("%s: section %u '%s' alignment %u, must be %u", name, i, sname, align,
                          KDRT__FILE_ALIGN);
        if (off % KDRT__FILE_ALIGN)
            return FORMAT("%s: section '%s' offset %llu is not a multiple of %u", name, sname,
                          ULL(off), KDRT__FILE_ALIGN);
        if (off > size || sz > size - off)
            return FORMAT("%s: section '%s' offset %llu + size %llu beyond file size %zu", name,
                          sname, ULL(off), ULL(sz), size);
        if (off < prev_end)
            return FORMAT("%s: section '%s' at offset %llu overlaps the %s ending at %llu", name,
                          sname, ULL(off), i ? "previous section" : "section table", ULL(prev_end));
        for (uint64_t p = prev_end; p < off; p++)
            if (d[p]) return FORMAT("%s: padding byte at offset %llu is not zero", name, ULL(p));
        prev_end = off + sz;
        if (!kdrt__file_section_name(type)) {
            if (v->minor > KDRT__FILE_MINOR) {
                v->unknown_sections++;
                continue;
            }
            return FORMAT("%s: unknown section type %u in a version %u.%u file", name,
                          (unsigned)type, v->major, v->minor);
        }
        if (v->sec[type]) return FORMAT("%s: duplicate section '%s'", name, sname);
        if (type <= prev_type)
            return FORMAT("%s: section '%s' out of order (types must increase)", name, sname);
        prev_type = type;
        v->sec[type] = d + off;
        v->sec_offset[type] = off;
        v->sec_size[type] = sz;
        v->sec_checksum[type] = cks;
    }
    if (prev_end != size)
        return FORMAT("%s: %llu bytes after the last section", name, ULL(size - prev_end));
    return KDRT_OK;
}

/* R17: every section's checksum, unknown sections included (the table was checked). */
static kdrt_status check_checksums(const uint8_t *d, const char *name, const kdrt__file_view *v)
{
    for (uint32_t i = 0; i < v->section_count; i++) {
        const uint8_t *e = d + KDRT__FILE_HEADER_SIZE + (uint64_t)i * KDRT__FILE_ENTRY_SIZE;
        uint32_t type = rd32(e);
        uint64_t off = rd64(e + 8), sz = rd64(e + 16), cks = rd64(e + 24);
        uint64_t computed_s = XXH3_64bits(d + off, (size_t)sz);
        if (computed_s != cks) {
            const char *sname = kdrt__file_section_name(type);
            return kdrt__fail(KDRT_ERR_CHECKSUM,
                              "%s: section '%s' checksum mismatch (stored %016llx, computed %016llx)",
                              name, sname ? sname : "(unknown)", ULL(cks), ULL(computed_s));
        }
    }
    return KDRT_OK;
}

static kdrt_status check_sizes(const char *name, kdrt__file_view *v)
{
    for (uint32_t t = 1; t <= KDRT__SEC_LAST; t++) {
        const char *sname = section_info[t].name;
        if (!v->sec[t]) {
            if (section_info[t].required) return FORMAT("%s: missing section '%s'", name, sname);
            continue;
        }
        uint64_t sz = v->sec_size[t];
        if (section_info[t].fixed && sz != section_info[t].fixed)
            return FORMAT("%s: section '%s' has %llu bytes, must have %u", name, sname, ULL(sz),
                          section_info[t].fixed);
        if (section_info[t].record > 1 && sz % section_info[t].record)
            return FORMAT("%s: section '%s' size %llu is not a multiple of its %u-byte record",
                          name, sname, ULL(sz), section_info[t].record);
        if (!section_info[t].required && sz == 0)
            return FORMAT("%s: optional section '%s' is present but empty", name, sname);
    }
    v->vertex_count = v->sec_size[KDRT__SEC_VERTICES] / 12;
    v->normal_count = v->sec_size[KDRT__SEC_NORMALS] / 12;
    v->texcoord_count = v->sec_size[KDRT__SEC_TEXCOORDS] / 8;
    v->triangle_count = v->sec_size[KDRT__SEC_TRI_VERTEX] / 12;
    v->material_count = v->sec_size[KDRT__SEC_MATERIALS] / MATERIAL_RECORD;
    v->light_count = v->sec_size[KDRT__SEC_LIGHTS] / LIGHT_RECORD;
    v->node_count = v->sec_size[KDRT__SEC_NODES] / 8;
    v->leaf_ref_count = v->sec_size[KDRT__SEC_LEAF_REFS] / 4;
    const struct { const char *what; uint64_t count; } limits[] = {
        {"vertices", v->vertex_count}, {"normals", v->normal_count},
        {"texcoords", v->texcoord_count}, {"triangles", v->triangle_count},
        {"materials", v->material_count}, {"lights", v->light_count},
        {"leaf references", v->leaf_ref_count},
    };
    for (size_t i = 0; i < sizeof limits / sizeof *limits; i++)
        if (limits[i].count > 0xfffffffeu)
            return FORMAT("%s: %llu %s, more than 2^32-2", name, ULL(limits[i].count), limits[i].what);
    if (v->node_count == 0) return FORMAT("%s: section 'nodes' is empty (the root is required)", name);
    if (v->node_count > (uint64_t)KDRT__NODE_MAX_INDEX + 1)
        return FORMAT("%s: %llu nodes, more than 2^30", name, ULL(v->node_count));
    const uint32_t per_triangle[] = {KDRT__SEC_TRI_NORMAL, KDRT__SEC_TRI_TEXCOORD,
                                     KDRT__SEC_TRI_MATERIAL, KDRT__SEC_TRI_DATA};
    for (size_t i = 0; i < 4; i++) {
        uint32_t t = per_triangle[i];
        if (v->sec[t] && v->sec_size[t] / section_info[t].record != v->triangle_count)
            return FORMAT("%s: section '%s' has %llu records for %llu triangles", name,
                          section_info[t].name, ULL(v->sec_size[t] / section_info[t].record),
                          ULL(v->triangle_count));
    }
    return KDRT_OK;
}

static kdrt_status check_small_sections(const char *name, kdrt__file_view *v)
{
    const uint8_t *p = v->sec[KDRT__SEC_PARAMS];
    v->tri_layout = rd32(p + 20);
    if (!all_zero(p + 24, 8)) return FORMAT("%s: reserved bytes of section 'params' are not zero", name);
    if (v->tri_layout > KDRT__TRI_WALD)
        return FORMAT("%s: unknown triangle record layout %u", name, (unsigned)v->tri_layout);
    if (v->tri_layout != KDRT__TRI_DEFAULT)
        return kdrt__fail(KDRT_ERR_UNSUPPORTED,
                          "%s: triangle records use layout %u (%s); this library is built for %u",
                          name, (unsigned)v->tri_layout,
                          v->tri_layout == KDRT__TRI_WALD ? "projection" : "watertight",
                          (unsigned)KDRT__TRI_DEFAULT);

    const uint8_t *st = v->sec[KDRT__SEC_STATS];
    if (rd32(st + 44) != 0) return FORMAT("%s: reserved field of section 'stats' is not zero", name);
    if (rdf64(st + 72) != 0.0 || (rd64(st + 72) >> 63))
        return FORMAT("%s: stats build_seconds must be stored as 0", name);

    const uint8_t *b = v->sec[KDRT__SEC_BOUNDS];
    if (!all_zero(b + 24, 8)) return FORMAT("%s: reserved bytes of section 'bounds' are not zero", name);
    for (int k = 0; k < 3; k++) {
        float lo = rdf32(b + 4 * k), hi = rdf32(b + 12 + 4 * k);
        if (isnan(lo) || isnan(hi)) return FORMAT("%s: tree bounds are NaN", name);
        if (v->triangle_count && (!isfinite(lo) || !isfinite(hi) || lo > hi))
            return FORMAT("%s: tree bounds on axis %d are [%g, %g]", name, k, (double)lo, (double)hi);
    }

    const uint8_t *h = v->sec[KDRT__SEC_SCENE_HASH];
    v->scene_hash = rd64(h);
    if (rd64(h + 8) != 0) return FORMAT("%s: reserved field of section 'scene_hash' is not zero", name);
    return KDRT_OK;
}

static kdrt_status check_geometry(const char *name, const kdrt__file_view *v)
{
    const struct { uint32_t type; uint64_t floats; const char *what; } arrays[] = {
        {KDRT__SEC_VERTICES, v->vertex_count * 3, "vertex"},
        {KDRT__SEC_NORMALS, v->normal_count * 3, "normal"},
        {KDRT__SEC_TEXCOORDS, v->texcoord_count * 2, "texcoord"},
    };
    for (size_t i = 0; i < 3; i++) {
        if (!v->sec[arrays[i].type]) continue;
        size_t n = (size_t)arrays[i].floats, bad = first_non_finite((const float *)v->sec[arrays[i].type], n);
        if (bad < n)
            return FORMAT("%s: %s %zu has a NaN or infinite coordinate", name, arrays[i].what,
                          bad / (arrays[i].type == KDRT__SEC_TEXCOORDS ? 2 : 3));
    }
    const struct { uint32_t type; uint64_t limit; bool invalid_ok; const char *what; } refs[] = {
        {KDRT__SEC_TRI_VERTEX, v->vertex_count, false, "vertex"},
        {KDRT__SEC_TRI_NORMAL, v->normal_count, true, "normal"},
        {KDRT__SEC_TRI_TEXCOORD, v->texcoord_count, true, "texcoord"},
        {KDRT__SEC_TRI_MATERIAL, v->material_count, true, "material"},
    };
    for (size_t i = 0; i < 4; i++) {
        const uint32_t *idx = (const uint32_t *)v->sec[refs[i].type];
        if (!idx) continue;
        size_t n = (size_t)(v->sec_size[refs[i].type] / 4);
        uint32_t limit = (uint32_t)refs[i].limit;
        /* One pass with a branch-free "any bad" accumulator, then locate the culprit. */
        uint32_t bad = 0;
        if (refs[i].invalid_ok)
            for (size_t j = 0; j < n; j++) bad |= (idx[j] >= limit) & (idx[j] != KDRT_INVALID_ID);
        else
            for (size_t j = 0; j < n; j++) bad |= idx[j] >= limit;
        if (!bad) continue;
        size_t per = refs[i].type == KDRT__SEC_TRI_MATERIAL ? 1 : 3;
        for (size_t j = 0; j < n; j++)
            if (idx[j] >= limit && !(refs[i].invalid_ok && idx[j] == KDRT_INVALID_ID))
                return FORMAT("%s: triangle %zu: %s index %u out of range (%u %ss)", name, j / per,
                              refs[i].what, idx[j], limit, refs[i].what);
    }
    return KDRT_OK;
}

static kdrt_status check_materials_lights(const char *name, const kdrt__file_view *v)
{
    const uint8_t *m = v->sec[KDRT__SEC_MATERIALS];
    const char *names = (const char *)v->sec[KDRT__SEC_MATERIAL_NAMES];
    uint64_t names_size = v->sec_size[KDRT__SEC_MATERIAL_NAMES], running = 0;
    for (uint64_t i = 0; i < v->material_count; i++, m += MATERIAL_RECORD) {
        if (first_non_finite((const float *)m, 19) < 19)
            return FORMAT("%s: material %llu has a NaN or infinite field", name, ULL(i));
        if (!all_zero(m + 88, 8))
            return FORMAT("%s: reserved bytes of material %llu are not zero", name, ULL(i));
        uint32_t off = rd32(m + 80), len = rd32(m + 84);
        if (off != running)
            return FORMAT("%s: material %llu name offset %u, expected %llu (names are stored in order)",
                          name, ULL(i), off, ULL(running));
        if (len == 0) return FORMAT("%s: material %llu has an empty name", name, ULL(i));
        if ((uint64_t)off + len >= names_size || names[off + len] != '\0' ||
            memchr(names + off, '\0', len) != NULL)
            return FORMAT("%s: material %llu name (offset %u, length %u) is not a NUL-terminated "
                          "string inside section 'material_names' (%llu bytes)", name, ULL(i), off,
                          len, ULL(names_size));
        running = (uint64_t)off + len + 1;
    }
    if (running != names_size)
        return FORMAT("%s: section 'material_names' has %llu bytes, the names use %llu", name,
                      ULL(names_size), ULL(running));
    const uint8_t *l = v->sec[KDRT__SEC_LIGHTS];
    for (uint64_t i = 0; i < v->light_count; i++, l += LIGHT_RECORD) {
        kdrt_light light;
        memcpy(&light, l, sizeof light);
        if (light.type < KDRT_LIGHT_POINT || light.type > KDRT_LIGHT_TRIANGLES)
            return FORMAT("%s: light %llu has unknown type %d", name, ULL(i), (int)light.type);
        if (first_non_finite((const float *)(l + 8), 21) < 21)
            return FORMAT("%s: light %llu has a NaN or infinite field", name, ULL(i));
        if (!(light.attenuation[0] >= 0 && light.attenuation[1] >= 0 && light.attenuation[2] >= 0 &&
              light.attenuation[0] + light.attenuation[1] + light.attenuation[2] > 0))
            return FORMAT("%s: light %llu attenuation terms must be >= 0 and not all 0", name, ULL(i));
        if (light.type == KDRT_LIGHT_TRIANGLES && light.material >= v->material_count)
            return FORMAT("%s: light %llu material %u out of range (%llu materials)", name, ULL(i),
                          light.material, ULL(v->material_count));
        if (!all_zero(l + 92, 4))
            return FORMAT("%s: reserved bytes of light %llu are not zero", name, ULL(i));
        const char *shape = kdrt__light_shape_problem(&light);
        if (shape) return FORMAT("%s: light %llu: %s", name, ULL(i), shape);
    }
    return KDRT_OK;
}

/* Triangle records must be those the library computes from the vertices, so a loaded tree
 * answers exactly like a freshly built one. The watertight record is a copy of the vertices,
 * which makes the comparison exact on any machine; projection records are only checked for the
 * one field used as an index. */
static kdrt_status check_tri_data(const char *name, const kdrt__file_view *v)
{
    const kdrt__tri *tris = (const kdrt__tri *)v->sec[KDRT__SEC_TRI_DATA];
    const uint32_t *tv = (const uint32_t *)v->sec[KDRT__SEC_TRI_VERTEX];
    const float *pos = (const float *)v->sec[KDRT__SEC_VERTICES];
    for (uint64_t i = 0; i < v->triangle_count; i++) {
        if (v->tri_layout == KDRT__TRI_WATERTIGHT) {
            /* bitwise equality with the record kdrt__tri_make_watertight() builds, without
             * building it: the three vertices, then three zero words */
            uint32_t rec[12], diff = 0;
            memcpy(rec, &tris[i], sizeof rec);
            for (int k = 0; k < 3; k++) {
                uint32_t p[3];
                memcpy(p, pos + 3 * (size_t)tv[3 * i + k], sizeof p);
                diff |= (rec[3 * k] ^ p[0]) | (rec[3 * k + 1] ^ p[1]) | (rec[3 * k + 2] ^ p[2]);
            }
            diff |= rec[9] | rec[10] | rec[11];
            if (KDRT__UNLIKELY(diff != 0))
                return FORMAT("%s: triangle record %llu does not match its vertices", name, ULL(i));
        } else {
            uint32_t k;
            memcpy(&k, &tris[i].data[3], 4);
            if (k > 3) return FORMAT("%s: triangle record %llu has projection axis %u", name, ULL(i), k);
        }
    }
    return KDRT_OK;
}

/* A node still to visit with its depth and cell. The cell is kept as separate floats and copied
 * float by float: copying whole structs right after a partial write stalls on store forwarding,
 * which made the walk three times slower. */
typedef struct dfs_entry {
    uint32_t node, depth;
    float lo[3], hi[3];
} dfs_entry;

/* Subtrees below this depth are walked as separate tasks (at most 2^depth of them). */
#define WALK_SPLIT_DEPTH 7u
#define WALK_MAX_TASKS (1u << WALK_SPLIT_DEPTH)

typedef struct walk_shared {
    const char *name;
    const kdrt__node *nodes;
    uint32_t n;
    uint64_t leaf_ref_count;
    uint8_t *reached;          /* reached[c] = 1 once c was met as a child */
    uint64_t total_visits;     /* atomic: all walks together, to stop a DAG early */
} walk_shared;

typedef struct walk_result {
    kdrt_status status;
    uint64_t visits, leaves, empty;
    uint32_t max_depth;
    char msg[320];
} walk_result;

static void walk_fail(walk_result *w, kdrt_status st)
{
    w->status = st;
    snprintf(w->msg, sizeof w->msg, "%s", kdrt_last_error());
}

/* Depth-first walk from `start`. With a frontier, inner nodes at depth `split_depth` are handed
 * out instead of walked. Each inner node: split finite and inside the cell (R34), children after
 * it and in range (R35), children at depth <= 64 (R36); each leaf: list inside leaf_refs (R33).
 * Children are marked in `reached`; R37/R38 are decided from the marks and visit counts later:
 * if every non-root node was reached and exactly n nodes were visited, every node has exactly
 * one parent. A node with two parents makes the walk visit more than n nodes, so the walks stop
 * once the shared count passes n: the time stays linear even for a hostile DAG. */
static void walk(walk_shared *c, const dfs_entry *start, uint32_t split_depth, dfs_entry *frontier,
                 size_t *frontier_count, walk_result *w)
{
    const char *name = c->name;
    const kdrt__node *nodes = c->nodes;
    const uint32_t n = c->n;
    const uint64_t leaf_ref_count = c->leaf_ref_count;
    uint8_t *reached = c->reached;
    /* One pending sibling per level at most, so the stack never exceeds the depth limit. */
    dfs_entry stack[KDRT__FILE_MAX_DEPTH + 2];
    float lo[3], hi[3];
    for (int k = 0; k < 3; k++) {
        lo[k] = start->lo[k];
        hi[k] = start->hi[k];
    }
    size_t top = 0;
    uint32_t node = start->node, depth = start->depth, max_depth = 0;
    uint64_t visits = 0, leaves = 0, empty = 0, unpublished = 0;
    for (;;) {
        const kdrt__node nd = nodes[node];
        if (!kdrt__node_is_leaf(&nd) && frontier && depth == split_depth) {
            dfs_entry *f = &frontier[(*frontier_count)++];
            f->node = node;
            f->depth = depth;
            for (int k = 0; k < 3; k++) {
                f->lo[k] = lo[k];
                f->hi[k] = hi[k];
            }
            goto next;
        }
        visits++;
        if (KDRT__UNLIKELY(++unpublished == 4096)) {
            if (__atomic_add_fetch(&c->total_visits, unpublished, __ATOMIC_RELAXED) > n) {
                walk_fail(w, FORMAT("%s: a node has two parents (the walk from the root meets "
                                    "more than the %u nodes)", name, n));
                break;
            }
            unpublished = 0;
        }
        if (kdrt__node_is_leaf(&nd)) {
            uint64_t first = kdrt__node_index(&nd), count = nd.word.prim_count;
            if (KDRT__UNLIKELY(first + count > leaf_ref_count)) {
                walk_fail(w, FORMAT("%s: node %u: leaf list [%llu, %llu) beyond the %llu leaf references",
                                    name, node, ULL(first), ULL(first + count), ULL(leaf_ref_count)));
                break;
            }
            if (depth > max_depth) max_depth = depth;
            leaves++;
            empty += count == 0;
            goto next;
        }
        {
            uint32_t axis = kdrt__node_axis(&nd), left = kdrt__node_index(&nd);
            float split = nd.word.split;
            if (KDRT__UNLIKELY(!isfinite(split) || split < lo[axis] || split > hi[axis])) {
                walk_fail(w, FORMAT("%s: node %u: split %g on axis %u outside its cell [%g, %g]", name,
                                    node, (double)split, axis, (double)lo[axis], (double)hi[axis]));
                break;
            }
            if (KDRT__UNLIKELY(left <= node || left >= n - 1)) {
                walk_fail(w, FORMAT("%s: node %u: children %u and %u must lie in (%u, %u)", name, node,
                                    left, left + 1, node, n));
                break;
            }
            if (KDRT__UNLIKELY(depth + 1 > KDRT__FILE_MAX_DEPTH)) {
                walk_fail(w, FORMAT("%s: node %u: children at depth %u, deeper than %u", name, node,
                                    depth + 1, KDRT__FILE_MAX_DEPTH));
                break;
            }
            /* relaxed atomic stores: plain moves, and well defined if two walks meet */
            __atomic_store_n(&reached[left], 1, __ATOMIC_RELAXED);
            __atomic_store_n(&reached[left + 1], 1, __ATOMIC_RELAXED);
            dfs_entry *r = &stack[top++];
            r->node = left + 1;
            r->depth = depth + 1;
            for (int k = 0; k < 3; k++) {
                r->lo[k] = lo[k];
                r->hi[k] = hi[k];
            }
            r->lo[axis] = split;
            hi[axis] = split;
            node = left;
            depth++;
            continue;
        }
    next:
        if (!top) break;
        top--;
        node = stack[top].node;
        depth = stack[top].depth;
        for (int k = 0; k < 3; k++) {
            lo[k] = stack[top].lo[k];
            hi[k] = stack[top].hi[k];
        }
    }
    __atomic_add_fetch(&c->total_visits, unpublished, __ATOMIC_RELAXED);
    w->visits = visits;
    w->leaves = leaves;
    w->empty = empty;
    w->max_depth = max_depth;
}

/* R32: leaf references name existing triangles. */
static kdrt_status check_leaf_refs(const char *name, const kdrt__file_view *v)
{
    const uint32_t *refs = (const uint32_t *)v->sec[KDRT__SEC_LEAF_REFS];
    uint32_t tri_count = (uint32_t)v->triangle_count, bad = 0;
    for (uint64_t i = 0; i < v->leaf_ref_count; i++) bad |= refs[i] >= tri_count;
    if (bad)
        for (uint64_t i = 0; i < v->leaf_ref_count; i++)
            if (refs[i] >= tri_count)
                return FORMAT("%s: leaf reference %llu names triangle %u (%u triangles)", name,
                              ULL(i), refs[i], tri_count);
    return KDRT_OK;
}

/* A check run as one task: its status and its message, copied off its thread. */
typedef struct task_result {
    kdrt_status status;
    char msg[320];
} task_result;

static void task_run(task_result *t, kdrt_status st)
{
    t->status = st;
    if (st) snprintf(t->msg, sizeof t->msg, "%s", kdrt_last_error());
}

/* Files above this size are checked by two threads. */
#define PARALLEL_CHECK_BYTES ((size_t)8 << 20)

kdrt_status kdrt__file_check(const uint8_t *data, size_t size, const char *name, kdrt__file_view *v)
{
    memset(v, 0, sizeof *v);
    v->data = data;
    v->size = size;
    kdrt_status s = check_header_and_table(data, size, name, v);
    if (s) return s;
    /* The sizes give every count the later checks index with; cheap, so done first. */
    task_result sizes = {KDRT_OK, ""};
    s = check_sizes(name, v);
    if (!s) s = check_small_sections(name, v);
    task_run(&sizes, s);
    const bool content = sizes.status == KDRT_OK;

    /* The remaining checks read the image and write only their own results, and each is safe on
     * any bytes once the table and sizes are checked, so they run as tasks on two threads; the
     * results are reported in the spec's rule order. */
    enum { T_SUMS, T_GEOMETRY, T_MATERIALS, T_TRIS, T_REFS, T_COUNT };
    task_result task[T_COUNT];
    memset(task, 0, sizeof task);
    uint64_t scene_hash = 0;
    walk_shared ws = {name, (const kdrt__node *)v->sec[KDRT__SEC_NODES], (uint32_t)v->node_count,
                      v->leaf_ref_count, NULL, 0};
    walk_result top_walk, *walks = NULL;
    dfs_entry *frontier = NULL;
    size_t frontier_count = 0;
    memset(&top_walk, 0, sizeof top_walk);
    if (content) {
        ws.reached = calloc(ws.n, 1);
        frontier = malloc(WALK_MAX_TASKS * sizeof *frontier);
        walks = calloc(WALK_MAX_TASKS, sizeof *walks);
        if (!ws.reached || !frontier || !walks) {
            free(ws.reached);
            free(frontier);
            free(walks);
            return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "%s: out of memory checking nodes", name);
        }
        dfs_entry root;
        const uint8_t *b = v->sec[KDRT__SEC_BOUNDS];
        root.node = 0;
        root.depth = 0;
        for (int k = 0; k < 3; k++) {
            root.lo[k] = rdf32(b + 4 * k);
            root.hi[k] = rdf32(b + 12 + 4 * k);
        }
        walk(&ws, &root, WALK_SPLIT_DEPTH, frontier, &frontier_count, &top_walk);
    }
    const bool parallel = size >= PARALLEL_CHECK_BYTES;
#pragma omp parallel num_threads(2) if (parallel)
#pragma omp single
    {
#pragma omp task
        {
            task_run(&task[T_SUMS], check_checksums(data, name, v));
            if (!task[T_SUMS].status) scene_hash = view_scene_hash(v);
        }
        if (content) {
            /* the triangle records are compared with the vertices their indices name, so
             * only after the indices are known to be in range */
#pragma omp task
            {
                task_run(&task[T_GEOMETRY], check_geometry(name, v));
                if (!task[T_GEOMETRY].status) task_run(&task[T_TRIS], check_tri_data(name, v));
            }
#pragma omp task
            task_run(&task[T_MATERIALS], check_materials_lights(name, v));
#pragma omp task
            task_run(&task[T_REFS], check_leaf_refs(name, v));
            if (!top_walk.status)
                for (size_t i = 0; i < frontier_count; i++) {
#pragma omp task firstprivate(i)
                    walk(&ws, &frontier[i], 0, NULL, NULL, &walks[i]);
                }
        }
#pragma omp taskwait
    }

    kdrt_status result = KDRT_OK;
    const char *msg = NULL;
    const task_result *ordered[] = {&task[T_SUMS], &sizes, &task[T_GEOMETRY], &task[T_MATERIALS],
                                    &task[T_TRIS], &task[T_REFS]};
    for (size_t i = 0; i < sizeof ordered / sizeof *ordered && !result; i++)
        if (ordered[i]->status) result = ordered[i]->status, msg = ordered[i]->msg;
    if (!result && top_walk.status) result = top_walk.status, msg = top_walk.msg;
    uint64_t visits = top_walk.visits, leaves = top_walk.leaves, empty = top_walk.empty;
    uint32_t max_depth = top_walk.max_depth;
    for (size_t i = 0; i < frontier_count && !result; i++) {
        if (walks[i].status) result = walks[i].status, msg = walks[i].msg;
        visits += walks[i].visits;
        leaves += walks[i].leaves;
        empty += walks[i].empty;
        if (walks[i].max_depth > max_depth) max_depth = walks[i].max_depth;
    }
    if (result) {
        /* msg may point into walks[]: record it before freeing */
        kdrt__fail(result, "%s", msg);
        free(ws.reached);
        free(frontier);
        free(walks);
        return result;
    }
    /* R37, R38 (see walk()). */
    uint32_t unreached = 0;
    for (uint32_t i = 1; i < ws.n && !unreached; i++)
        if (!ws.reached[i]) unreached = i;
    free(ws.reached);
    free(frontier);
    free(walks);
    if (visits > ws.n)
        return FORMAT("%s: a node has two parents (the walk from the root meets %llu nodes, there are %u)",
                      name, ULL(visits), ws.n);
    if (unreached || visits < ws.n)
        return FORMAT("%s: node %u is unreachable from the root", name, unreached);
    v->leaf_depth_max = max_depth;
    /* R39: triangle_refs counts the leaf_refs entries, as kdrt__tree_compute_stats does;
     * max_depth is the depth of the deepest leaf, root = 0. */
    const uint8_t *st = v->sec[KDRT__SEC_STATS];
    const struct { const char *what; uint64_t stored, measured; } agree[] = {
        {"node_count", rd64(st), ws.n},
        {"leaf_count", rd64(st + 8), leaves},
        {"empty_leaf_count", rd64(st + 16), empty},
        {"triangle_refs", rd64(st + 24), v->leaf_ref_count},
        {"max_depth", rd32(st + 40), max_depth},
    };
    for (size_t i = 0; i < sizeof agree / sizeof *agree; i++)
        if (agree[i].stored != agree[i].measured)
            return FORMAT("%s: stats %s is %llu, the nodes give %llu", name, agree[i].what,
                          ULL(agree[i].stored), ULL(agree[i].measured));
    /* R40 */
    if (scene_hash != v->scene_hash)
        return kdrt__fail(KDRT_ERR_CHECKSUM,
                          "%s: scene hash mismatch (stored %016llx, computed %016llx)", name,
                          ULL(v->scene_hash), ULL(scene_hash));
    return KDRT_OK;
}

/* ------------------------------------------------------------------------------------------ */
/* Mapping                                                                                     */
/* ------------------------------------------------------------------------------------------ */

/* One read-only mapping shared by a loaded tree and its scene; the last owner unmaps it. */
typedef struct kdrt__file_map {
    kdrt__refcount refs;
    void *addr;
    size_t size;
} kdrt__file_map;

static void map_release(void *p)
{
    kdrt__file_map *m = p;
    if (!m || !kdrt__ref_dec(&m->refs)) return;
    if (m->addr && m->size) munmap(m->addr, m->size);
    free(m);
}

static kdrt_status map_file(const char *path, kdrt__file_map **out)
{
    *out = NULL;
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) return kdrt__fail(KDRT_ERR_IO, "%s: cannot open: %s", path, strerror(errno));
    struct stat st;
    if (fstat(fd, &st) != 0) {
        int err = errno;
        close(fd);
        return kdrt__fail(KDRT_ERR_IO, "%s: cannot stat: %s", path, strerror(err));
    }
    if (!S_ISREG(st.st_mode)) {
        close(fd);
        return kdrt__fail(KDRT_ERR_IO, "%s: not a regular file", path);
    }
    if ((uint64_t)st.st_size > SIZE_MAX) {
        close(fd);
        return kdrt__fail(KDRT_ERR_LIMIT, "%s: file too large to map", path);
    }
    kdrt__file_map *m = calloc(1, sizeof *m);
    if (!m) {
        close(fd);
        return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "%s: out of memory", path);
    }
    kdrt__ref_init(&m->refs);
    m->size = (size_t)st.st_size;
    if (m->size) {
        /* MAP_POPULATE: verification reads every page anyway; faulting them in one call is
         * measurably faster than one fault per page. */
        void *a = mmap(NULL, m->size, PROT_READ, MAP_PRIVATE | MAP_POPULATE, fd, 0);
        if (a == MAP_FAILED) {
            int err = errno;
            close(fd);
            free(m);
            return kdrt__fail(KDRT_ERR_IO, "%s: cannot map: %s", path, strerror(err));
        }
        m->addr = a;
    }
    close(fd);
    *out = m;
    return KDRT_OK;
}

static kdrt_status host_check(void)
{
    if (!KDRT__HOST_LE)
        return kdrt__fail(KDRT_ERR_UNSUPPORTED, ".kdtree files are only supported on little-endian hosts");
    return KDRT_OK;
}

/* ------------------------------------------------------------------------------------------ */
/* Loading                                                                                     */
/* ------------------------------------------------------------------------------------------ */

/* Bytes of a file's node, leaf-list and triangle sections (the stats section's `bytes`). */
static uint64_t file_array_bytes(uint64_t nodes, uint64_t refs, uint64_t tris)
{
    return nodes * 8 + refs * 4 + tris * 48;
}

static kdrt_status make_tree(const kdrt__file_view *v, kdrt__file_map *map, const char *path,
                             kdrt_tree **out)
{
    kdrt_scene *s = NULL;
    kdrt_status st = kdrt__scene_new(&s);
    if (st) return st;
    /* Heap parts first: until the geometry pointers and the backing are set, freeing the scene
     * frees only heap memory. */
    const uint8_t *m = v->sec[KDRT__SEC_MATERIALS];
    const char *names = (const char *)v->sec[KDRT__SEC_MATERIAL_NAMES];
    for (uint64_t i = 0; i < v->material_count && !st; i++, m += MATERIAL_RECORD) {
        kdrt_material mat;
        memcpy(&mat, m, sizeof mat);
        st = kdrt__scene_push_material(s, &mat, names + rd32(m + 80), NULL);
    }
    if (!st && v->light_count) {
        s->lights = kdrt__malloc_array((size_t)v->light_count, sizeof(kdrt_light));
        if (!s->lights) st = kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "%s: out of memory", path);
        else {
            for (uint64_t i = 0; i < v->light_count; i++)
                memcpy(&s->lights[i], v->sec[KDRT__SEC_LIGHTS] + i * LIGHT_RECORD, sizeof(kdrt_light));
            s->light_count = s->light_capacity = (size_t)v->light_count;
        }
    }
    kdrt_tree *t = NULL;
    if (!st) {
        t = calloc(1, sizeof *t);
        if (!t) st = kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "%s: out of memory", path);
    }
    if (st) {
        kdrt__scene_free(s);
        return st;
    }

    /* The mapping is read-only; the scene is frozen, so nothing writes through these. */
    s->vertex_count = s->vertex_capacity = (size_t)v->vertex_count;
    s->positions = (float *)v->sec[KDRT__SEC_VERTICES];
    s->normal_count = s->normal_capacity = (size_t)v->normal_count;
    s->normals = (float *)v->sec[KDRT__SEC_NORMALS];
    s->texcoord_count = s->texcoord_capacity = (size_t)v->texcoord_count;
    s->texcoords = (float *)v->sec[KDRT__SEC_TEXCOORDS];
    s->triangle_count = s->triangle_capacity = (size_t)v->triangle_count;
    s->tri_vertex = (uint32_t *)v->sec[KDRT__SEC_TRI_VERTEX];
    s->tri_normal = (uint32_t *)v->sec[KDRT__SEC_TRI_NORMAL];
    s->tri_texcoord = (uint32_t *)v->sec[KDRT__SEC_TRI_TEXCOORD];
    s->tri_material = (uint32_t *)v->sec[KDRT__SEC_TRI_MATERIAL];
    s->frozen = true;
    kdrt__ref_inc(&map->refs);
    s->backing = map;
    s->backing_release = map_release;

    kdrt__ref_init(&t->refs);
    t->scene = s;
    const uint8_t *b = v->sec[KDRT__SEC_BOUNDS];
    for (int k = 0; k < 3; k++) {
        t->bounds_min[k] = rdf32(b + 4 * k);
        t->bounds_max[k] = rdf32(b + 12 + 4 * k);
    }
    t->node_count = (uint32_t)v->node_count;
    t->nodes = (const kdrt__node *)v->sec[KDRT__SEC_NODES];
    t->leaf_ref_count = (uint32_t)v->leaf_ref_count;
    t->leaf_refs = (const uint32_t *)v->sec[KDRT__SEC_LEAF_REFS];
    t->triangle_count = (uint32_t)v->triangle_count;
    t->tris = (const kdrt__tri *)v->sec[KDRT__SEC_TRI_DATA];

    const uint8_t *p = v->sec[KDRT__SEC_PARAMS];
    memset(&t->options, 0, sizeof t->options);
    t->options.cost_traversal = rdf32(p);
    t->options.cost_intersect = rdf32(p + 4);
    t->options.empty_bonus = rdf32(p + 8);
    t->options.max_depth = rd32(p + 12);
    t->options.min_leaf_size = rd32(p + 16);

    const uint8_t *sp = v->sec[KDRT__SEC_STATS];
    t->stats.node_count = rd64(sp);
    t->stats.leaf_count = rd64(sp + 8);
    t->stats.empty_leaf_count = rd64(sp + 16);
    t->stats.triangle_refs = rd64(sp + 24);
    t->stats.bytes = rd64(sp + 32);
    t->stats.max_depth = rd32(sp + 40);
    t->stats.average_leaf_depth = rdf64(sp + 48);
    t->stats.average_leaf_triangles = rdf64(sp + 56);
    t->stats.sah_cost = rdf64(sp + 64);
    t->stats.build_seconds = 0.0;

    kdrt__ref_inc(&map->refs);
    t->backing = map;
    t->backing_release = map_release;
    if ((st = kdrt__leaf_rows_build(t, t->tris, true)) != KDRT_OK) {
        kdrt__tree_free(t);
        return st;
    }
    if (t->nodes_owned) {
        /* leaf lists that shared entries, now one after the other: count them again */
        kdrt__tree_compute_stats(t);
    }
    /* what this tree holds: the mapped arrays, the leaf rows and any copy of the nodes */
    t->stats.bytes = file_array_bytes(v->node_count, v->leaf_ref_count, v->triangle_count) +
                     kdrt__leaf_rows_bytes(t) + (t->nodes_owned ? (uint64_t)v->node_count * 8 : 0);
    *out = t;
    return KDRT_OK;
}

/* What kdrt_tree_load and kdrt_tree_verify_file share: the host check, the mapping and every
 * check of the spec. *map is NULL when nothing was mapped; otherwise the caller releases it. */
static kdrt_status map_and_check(const char *path, kdrt__file_map **map, kdrt__file_view *view)
{
    *map = NULL;
    kdrt_status st = host_check();
    if (st) return st;
    kdrt__clear_error();
    if ((st = map_file(path, map))) {
        *map = NULL;
        return st;
    }
    return kdrt__file_check((*map)->addr, (*map)->size, path, view);
}

kdrt_status kdrt_tree_load(const char *path, kdrt_tree **out)
{
    if (out) *out = NULL;
    if (!out) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_tree_load: out is NULL");
    if (!path) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_tree_load: path is NULL");
    kdrt__file_map *map;
    kdrt__file_view view;
    kdrt_status st = map_and_check(path, &map, &view);
    if (!map) return st;
    if (!st) st = make_tree(&view, map, path, out);
    map_release(map); /* the tree and scene hold their own references */
    return st;
}

kdrt_status kdrt_tree_verify_file(const char *path)
{
    if (!path) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_tree_verify_file: path is NULL");
    kdrt__file_map *map;
    kdrt__file_view view;
    kdrt_status st = map_and_check(path, &map, &view);
    if (map) map_release(map);
    return st;
}

kdrt_status kdrt_tree_scene_hash(const kdrt_tree *tree, uint64_t *hash)
{
    if (!tree || !hash)
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_tree_scene_hash: NULL tree or hash");
    if (!tree->scene) return kdrt__fail(KDRT_ERR_INVALID_STATE, "kdrt_tree_scene_hash: tree has no scene");
    uint64_t h = kdrt__scene_hash(tree->scene);
    if (!h) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "kdrt_tree_scene_hash: out of memory");
    *hash = h;
    return KDRT_OK;
}

kdrt_status kdrt_scene_hash(const kdrt_scene *scene, uint64_t *hash)
{
    if (!scene || !hash)
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_scene_hash: NULL scene or hash");
    uint64_t h = kdrt__scene_hash(scene);
    if (!h) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "kdrt_scene_hash: out of memory");
    *hash = h;
    return KDRT_OK;
}

/* ------------------------------------------------------------------------------------------ */
/* Writing                                                                                     */
/* ------------------------------------------------------------------------------------------ */

typedef struct out_section {
    uint32_t type;
    const void *data;
    uint64_t size, offset, checksum;
} out_section;

static kdrt_status io_error(const char *path, const char *what, int err)
{
    if (err == ENOSPC || err == EDQUOT)
        return kdrt__fail(KDRT_ERR_IO, "%s: disk full while %s", path, what);
    return kdrt__fail(KDRT_ERR_IO, "%s: %s: %s", path, what, strerror(err));
}

static int write_all(int fd, const void *buf, uint64_t n)
{
    const uint8_t *p = buf;
    while (n) {
        size_t chunk = n > ((size_t)1 << 30) ? ((size_t)1 << 30) : (size_t)n;
        ssize_t w = write(fd, p, chunk);
        if (w < 0) {
            if (errno == EINTR) continue;
            return errno;
        }
        if (w == 0) return ENOSPC;
        p += w;
        n -= (uint64_t)w;
    }
    return 0;
}

/* Write the image to a temporary file beside path, then rename it over path: readers see the old
 * file or the new one, never a partial one (POSIX rename is atomic within a file system). */
static kdrt_status write_atomically(const char *path, const uint8_t *head, uint64_t head_size,
                                    const out_section *secs, size_t count)
{
    size_t len = strlen(path);
    char *tmp = malloc(len + 16);
    if (!tmp) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "%s: out of memory", path);
    const char *slash = strrchr(path, '/');
    size_t dir_len = slash ? (size_t)(slash - path) + 1 : 0;
    /* ".name.XXXXXX" in the same directory, so that rename() does not cross file systems. */
    snprintf(tmp, len + 16, "%.*s.%s.XXXXXX", (int)dir_len, path, path + dir_len);
    int fd = mkostemp(tmp, O_CLOEXEC);
    if (fd < 0) {
        int err = errno;
        free(tmp);
        return io_error(path, "cannot create a temporary file in the output directory", err);
    }
    static const uint8_t zeros[KDRT__FILE_ALIGN];
    uint64_t pos = head_size;
    int err = write_all(fd, head, head_size);
    const char *what = "writing";
    for (size_t i = 0; i < count && !err; i++) {
        if (secs[i].offset > pos) err = write_all(fd, zeros, secs[i].offset - pos);
        if (!err) err = write_all(fd, secs[i].data, secs[i].size);
        pos = secs[i].offset + secs[i].size;
    }
    /* Files are readable by all, like a file created with the usual umask 022. */
    if (!err && fchmod(fd, 0644) != 0) err = errno, what = "setting permissions";
    if (!err && fsync(fd) != 0) err = errno, what = "flushing to disk";
    if (close(fd) != 0 && !err) err = errno, what = "closing";
    if (!err && rename(tmp, path) != 0) err = errno, what = "renaming the temporary file over it";
    if (err) {
        unlink(tmp);
        free(tmp);
        return io_error(path, what, err);
    }
    free(tmp);
    /* Make the rename itself durable; failure here loses nothing already visible. */
    char *dir = strndup(path, dir_len ? dir_len : 1);
    if (dir) {
        int dfd = open(dir_len ? dir : ".", O_RDONLY | O_DIRECTORY | O_CLOEXEC);
        if (dfd >= 0) {
            fsync(dfd);
            close(dfd);
        }
        free(dir);
    }
    return KDRT_OK;
}

kdrt_status kdrt_tree_save(const kdrt_tree *tree, const char *path)
{
    if (!tree) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_tree_save: tree is NULL");
    if (!path || !*path) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_tree_save: path is NULL or empty");
    kdrt_status st = host_check();
    if (st) return st;
    const kdrt_scene *s = tree->scene;
    if (!s) return kdrt__fail(KDRT_ERR_INVALID_STATE, "kdrt_tree_save: tree has no scene");
    if (tree->triangle_count != s->triangle_count)
        return kdrt__fail(KDRT_ERR_INVALID_STATE, "kdrt_tree_save: tree has %u triangle records, scene %zu triangles",
                          tree->triangle_count, s->triangle_count);
    kdrt__clear_error();

    uint8_t params[PARAMS_SIZE] = {0}, stats[STATS_SIZE] = {0}, bounds[BOUNDS_SIZE] = {0},
            hash[HASH_SIZE] = {0};
    memcpy(params, &tree->options.cost_traversal, 4);
    memcpy(params + 4, &tree->options.cost_intersect, 4);
    memcpy(params + 8, &tree->options.empty_bonus, 4);
    wr32(params + 12, tree->options.max_depth);
    wr32(params + 16, tree->options.min_leaf_size);
    wr32(params + 20, (uint32_t)KDRT__TRI_DEFAULT);
    const kdrt_tree_stats *ts = &tree->stats;
    wr64(stats, ts->node_count);
    wr64(stats + 8, ts->leaf_count);
    wr64(stats + 16, ts->empty_leaf_count);
    wr64(stats + 24, ts->triangle_refs);
    /* the file's arrays, whatever the tree holds in memory (kdrt_tree_stats.bytes) */
    wr64(stats + 32, file_array_bytes(tree->node_count, tree->leaf_ref_count, tree->triangle_count));
    wr32(stats + 40, ts->max_depth);
    wrf64(stats + 48, ts->average_leaf_depth);
    wrf64(stats + 56, ts->average_leaf_triangles);
    wrf64(stats + 64, ts->sah_cost);
    /* build_seconds (stats + 72) stays 0: the file must not depend on the machine or its load. */
    memcpy(bounds, tree->bounds_min, 12);
    memcpy(bounds + 12, tree->bounds_max, 12);
    uint64_t scene_hash = kdrt__scene_hash(s);
    if (!scene_hash) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "%s: out of memory", path);
    wr64(hash, scene_hash);

    size_t names_size = 0;
    for (size_t i = 0; i < s->material_count; i++) names_size += strlen(s->material_names[i]) + 1;
    uint8_t *materials = kdrt__calloc_array(s->material_count, MATERIAL_RECORD);
    char *names = malloc(names_size ? names_size : 1);
    uint8_t *lights = kdrt__calloc_array(s->light_count, LIGHT_RECORD);
    uint8_t *head = NULL;
    const kdrt__tri *tris = NULL;
    kdrt__tri *tris_owned = NULL;
    const uint32_t *refs = NULL;
    uint32_t *refs_owned = NULL;
    if ((st = kdrt__tree_tris(tree, &tris, &tris_owned)) != KDRT_OK ||
        (st = kdrt__tree_refs(tree, &refs, &refs_owned)) != KDRT_OK) {
        char msg[256];
        snprintf(msg, sizeof msg, "%s", kdrt_last_error());
        st = kdrt__fail(st, "%s: %s", path, msg);
        goto done;
    }
    if (!materials || !names || !lights) {
        st = kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "%s: out of memory", path);
        goto done;
    }
    size_t name_offset = 0;
    for (size_t i = 0; i < s->material_count; i++) {
        size_t l = strlen(s->material_names[i]);
        material_record(materials + i * MATERIAL_RECORD, &s->materials[i], (uint32_t)name_offset, (uint32_t)l);
        memcpy(names + name_offset, s->material_names[i], l + 1);
        name_offset += l + 1;
    }
    for (size_t i = 0; i < s->light_count; i++) light_record(lights + i * LIGHT_RECORD, &s->lights[i]);

    scene_arrays a;
    scene_geometry_arrays(s, &a);
    a.data[KDRT__SEC_PARAMS] = params, a.size[KDRT__SEC_PARAMS] = PARAMS_SIZE;
    a.data[KDRT__SEC_STATS] = stats, a.size[KDRT__SEC_STATS] = STATS_SIZE;
    a.data[KDRT__SEC_BOUNDS] = bounds, a.size[KDRT__SEC_BOUNDS] = BOUNDS_SIZE;
    a.data[KDRT__SEC_SCENE_HASH] = hash, a.size[KDRT__SEC_SCENE_HASH] = HASH_SIZE;
    a.data[KDRT__SEC_TRI_DATA] = tris, a.size[KDRT__SEC_TRI_DATA] = (uint64_t)tree->triangle_count * 48;
    a.data[KDRT__SEC_MATERIALS] = materials, a.size[KDRT__SEC_MATERIALS] = (uint64_t)s->material_count * MATERIAL_RECORD;
    a.data[KDRT__SEC_MATERIAL_NAMES] = names, a.size[KDRT__SEC_MATERIAL_NAMES] = names_size;
    a.data[KDRT__SEC_LIGHTS] = lights, a.size[KDRT__SEC_LIGHTS] = (uint64_t)s->light_count * LIGHT_RECORD;
    a.data[KDRT__SEC_NODES] = tree->nodes, a.size[KDRT__SEC_NODES] = (uint64_t)tree->node_count * 8;
    a.data[KDRT__SEC_LEAF_REFS] = refs, a.size[KDRT__SEC_LEAF_REFS] = (uint64_t)tree->leaf_ref_count * 4;
    out_section secs[KDRT__SEC_LAST];
    size_t count = 0;
    for (uint32_t t = 1; t <= KDRT__SEC_LAST; t++) {
        if (!section_info[t].required && !a.present[t]) continue;
        secs[count].type = t;
        secs[count].data = a.data[t];
        secs[count].size = a.size[t];
        count++;
    }
    uint64_t table_bytes = count * KDRT__FILE_ENTRY_SIZE;
    uint64_t head_size = KDRT__FILE_HEADER_SIZE + table_bytes, pos = head_size;
    for (size_t i = 0; i < count; i++) {
        secs[i].offset = align_up(pos);
        pos = secs[i].offset + secs[i].size;
        /* XXH3 of an empty input is well defined; data may be NULL only when size is 0. */
        secs[i].checksum = XXH3_64bits(secs[i].size ? secs[i].data : "", (size_t)secs[i].size);
    }
    head = calloc(1, (size_t)head_size);
    if (!head) {
        st = kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "%s: out of memory", path);
        goto done;
    }
    memcpy(head, KDRT__FILE_MAGIC, 8);
    wr16(head + 8, KDRT__FILE_MAJOR);
    wr16(head + 10, KDRT__FILE_MINOR);
    wr32(head + 12, KDRT__FILE_HEADER_SIZE);
    wr32(head + 16, 0);
    wr32(head + 20, (uint32_t)count);
    wr64(head + 24, KDRT__FILE_HEADER_SIZE);
    wr64(head + 32, pos);
    for (size_t i = 0; i < count; i++) {
        uint8_t *e = head + KDRT__FILE_HEADER_SIZE + i * KDRT__FILE_ENTRY_SIZE;
        wr32(e, secs[i].type);
        wr32(e + 4, KDRT__FILE_ALIGN);
        wr64(e + 8, secs[i].offset);
        wr64(e + 16, secs[i].size);
        wr64(e + 24, secs[i].checksum);
    }
    wr64(head + 56, header_checksum(head, (size_t)table_bytes));
    st = write_atomically(path, head, head_size, secs, count);
done:
    kdrt__aligned_free(tris_owned);
    kdrt__aligned_free(refs_owned);
    free(head);
    free(materials);
    free(names);
    free(lights);
    return st;
}

/* ------------------------------------------------------------------------------------------ */
/* Description (kdbuild --info)                                                                */
/* ------------------------------------------------------------------------------------------ */

typedef struct text {
    char *buf;
    size_t size, len; /* len may exceed size: snprintf semantics */
} text;

static void put(text *t, const char *fmt, ...) KDRT__PRINTF(2, 3);
static void put(text *t, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    char *dst = t->buf && t->len < t->size ? t->buf + t->len : NULL;
    size_t room = dst ? t->size - t->len : 0;
    int n = vsnprintf(dst, room, fmt, ap);
    va_end(ap);
    if (n > 0) t->len += (size_t)n;
}

static void describe(text *t, const kdrt__file_view *v, bool json)
{
    const uint8_t *p = v->sec[KDRT__SEC_PARAMS], *st = v->sec[KDRT__SEC_STATS],
                  *b = v->sec[KDRT__SEC_BOUNDS];
    const char *layout = v->tri_layout == KDRT__TRI_WALD ? "projection" : "watertight";
    if (json) {
        put(t, "{\n  \"format_version\": \"%u.%u\",\n  \"file_size\": %zu,\n  \"flags\": %u,\n",
            v->major, v->minor, v->size, (unsigned)v->flags);
        put(t, "  \"scene_hash\": \"%016llx\",\n  \"sections\": [\n", ULL(v->scene_hash));
        bool first = true;
        for (uint32_t s = 1; s <= KDRT__SEC_LAST; s++) {
            if (!v->sec[s]) continue;
            put(t, "%s    {\"name\": \"%s\", \"type\": %u, \"offset\": %llu, \"size\": %llu, "
                   "\"checksum\": \"%016llx\"}", first ? "" : ",\n", section_info[s].name, s,
                ULL(v->sec_offset[s]), ULL(v->sec_size[s]), ULL(v->sec_checksum[s]));
            first = false;
        }
        put(t, "\n  ],\n  \"unknown_sections\": %u,\n", v->unknown_sections);
        put(t, "  \"counts\": {\"vertices\": %llu, \"normals\": %llu, \"texcoords\": %llu, "
               "\"triangles\": %llu, \"materials\": %llu, \"lights\": %llu},\n",
            ULL(v->vertex_count), ULL(v->normal_count), ULL(v->texcoord_count),
            ULL(v->triangle_count), ULL(v->material_count), ULL(v->light_count));
        put(t, "  \"build\": {\"cost_traversal\": %.9g, \"cost_intersect\": %.9g, \"empty_bonus\": %.9g, "
               "\"max_depth\": %u, \"min_leaf_size\": %u, \"triangle_test\": \"%s\"},\n",
            (double)rdf32(p), (double)rdf32(p + 4), (double)rdf32(p + 8), rd32(p + 12), rd32(p + 16), layout);
        put(t, "  \"bounds\": {\"min\": [%.9g, %.9g, %.9g], \"max\": [%.9g, %.9g, %.9g]},\n",
            (double)rdf32(b), (double)rdf32(b + 4), (double)rdf32(b + 8), (double)rdf32(b + 12),
            (double)rdf32(b + 16), (double)rdf32(b + 20));
        put(t, "  \"stats\": {\"node_count\": %llu, \"leaf_count\": %llu, \"empty_leaf_count\": %llu, "
               "\"triangle_refs\": %llu, \"bytes\": %llu, \"max_depth\": %u, "
               "\"average_leaf_depth\": %.9g, \"average_leaf_triangles\": %.9g, \"sah_cost\": %.9g}\n}\n",
            ULL(rd64(st)), ULL(rd64(st + 8)), ULL(rd64(st + 16)), ULL(rd64(st + 24)),
            ULL(rd64(st + 32)), rd32(st + 40), rdf64(st + 48), rdf64(st + 56), rdf64(st + 64));
        return;
    }
    put(t, "format      .kdtree %u.%u, %zu bytes, flags 0x%08x, %u sections", v->major, v->minor,
        v->size, (unsigned)v->flags, v->section_count);
    if (v->unknown_sections) put(t, " (%u of a newer minor version skipped)", v->unknown_sections);
    put(t, "\nscene hash  %016llx\n", ULL(v->scene_hash));
    put(t, "scene       %llu triangles, %llu vertices, %llu normals, %llu texcoords, %llu materials, "
           "%llu lights\n", ULL(v->triangle_count), ULL(v->vertex_count), ULL(v->normal_count),
        ULL(v->texcoord_count), ULL(v->material_count), ULL(v->light_count));
    put(t, "bounds      (%g, %g, %g) - (%g, %g, %g)\n", (double)rdf32(b), (double)rdf32(b + 4),
        (double)rdf32(b + 8), (double)rdf32(b + 12), (double)rdf32(b + 16), (double)rdf32(b + 20));
    put(t, "build       cost_traversal %g, cost_intersect %g, empty_bonus %g, max_depth %u%s, "
           "min_leaf_size %u, %s triangle test\n", (double)rdf32(p), (double)rdf32(p + 4),
        (double)rdf32(p + 8), rd32(p + 12), rd32(p + 12) ? "" : " (automatic)", rd32(p + 16), layout);
    put(t, "tree        %llu nodes, %llu leaves (%llu empty), %llu triangle refs, max depth %u\n",
        ULL(rd64(st)), ULL(rd64(st + 8)), ULL(rd64(st + 16)), ULL(rd64(st + 24)), rd32(st + 40));
    put(t, "            average leaf depth %.2f, %.2f triangles per non-empty leaf, SAH cost %.3f, "
           "%llu bytes\n", rdf64(st + 48), rdf64(st + 56), rdf64(st + 64), ULL(rd64(st + 32)));
    put(t, "sections    %-15s %5s %12s %12s  %s\n", "name", "type", "offset", "size", "xxh3");
    for (uint32_t s = 1; s <= KDRT__SEC_LAST; s++) {
        if (!v->sec[s]) continue;
        put(t, "            %-15s %5u %12llu %12llu  %016llx\n", section_info[s].name, s,
            ULL(v->sec_offset[s]), ULL(v->sec_size[s]), ULL(v->sec_checksum[s]));
    }
}

kdrt_status kdrt_tree_file_info(const char *path, uint32_t flags, char *buf, size_t size,
                                size_t *needed)
{
    if (!path) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_tree_file_info: path is NULL");
    if (!buf && size) return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_tree_file_info: buf is NULL but size is %zu", size);
    if (flags & ~KDRT_FILE_INFO_JSON)
        return kdrt__fail(KDRT_ERR_INVALID_ARGUMENT, "kdrt_tree_file_info: unknown flags 0x%x", (unsigned)flags);
    kdrt_status st = host_check();
    if (st) return st;
    kdrt__clear_error();
    kdrt__file_map *map;
    if ((st = map_file(path, &map))) return st;
    kdrt__file_view view;
    st = kdrt__file_check(map->addr, map->size, path, &view);
    if (!st) {
        text t = {buf, size, 0};
        describe(&t, &view, (flags & KDRT_FILE_INFO_JSON) != 0);
        if (buf && size) buf[t.len < size ? t.len : size - 1] = '\0';
        if (needed) *needed = t.len + 1;
    }
    map_release(map);
    return st;
}
