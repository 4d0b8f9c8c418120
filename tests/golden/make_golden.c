/* make_golden.c - writes the golden .kdtree files of tests/golden and their MANIFEST.
 *
 *     build-x/tests/cli/make_golden tests/golden [path/to/CornellBox-Original.obj]
 *
 * Valid files: the cube of tests/unit/test_format.c (make_cube there must stay identical to the
 * one here), the Cornell box, a hand-made three-node tree, and two files of a newer minor version
 * (an unknown extra section; an optional flag bit). Invalid files: one per rejection rule of
 * spec/kdtree-format.md ("Reader requirements"), each made from a valid image by the single edit
 * named in its MANIFEST line, with every checksum recomputed afterwards unless the rule is about
 * checksums, so that the file is rejected by that rule and not by an earlier one.
 *
 * MANIFEST lines: "FILE STATUS RULE - how it was made". test_format.c checks each file against
 * its STATUS. Regenerate after a format change (and bump the format version). */
#include "io/kdtree_file.h"
#include "kdrt.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <xxhash.h>

/* ------------------------------------------------------------------------------------------ */
/* An editable image: header fields and a list of sections                                     */
/* ------------------------------------------------------------------------------------------ */

typedef struct sec {
    uint32_t type;
    uint8_t *data;
    uint64_t size;
} sec;

typedef struct img {
    uint16_t major, minor;
    uint32_t flags;
    int count;
    sec s[64];
} img;

static uint32_t rd32(const uint8_t *p) { uint32_t x; memcpy(&x, p, 4); return x; }
static uint64_t rd64(const uint8_t *p) { uint64_t x; memcpy(&x, p, 8); return x; }
static void wr16(uint8_t *p, uint16_t x) { memcpy(p, &x, 2); }
static void wr32(uint8_t *p, uint32_t x) { memcpy(p, &x, 4); }
static void wr64(uint8_t *p, uint64_t x) { memcpy(p, &x, 8); }
static void wrf32(uint8_t *p, float x) { memcpy(p, &x, 4); }

static void *xmalloc(size_t n)
{
    void *p = calloc(1, n ? n : 1);
    if (!p) abort();
    return p;
}

static img parse(const uint8_t *d)
{
    img m;
    memset(&m, 0, sizeof m);
    memcpy(&m.major, d + 8, 2);
    memcpy(&m.minor, d + 10, 2);
    m.flags = rd32(d + 16);
    m.count = (int)rd32(d + 20);
    for (int i = 0; i < m.count; i++) {
        const uint8_t *e = d + 64 + 32 * i;
        m.s[i].type = rd32(e);
        m.s[i].size = rd64(e + 16);
        m.s[i].data = xmalloc(m.s[i].size);
        memcpy(m.s[i].data, d + rd64(e + 8), m.s[i].size);
    }
    return m;
}

static img clone(const img *a)
{
    img m = *a;
    for (int i = 0; i < m.count; i++) {
        m.s[i].data = xmalloc(m.s[i].size);
        memcpy(m.s[i].data, a->s[i].data, m.s[i].size);
    }
    return m;
}

static void drop(img *m)
{
    for (int i = 0; i < m->count; i++) free(m->s[i].data);
}

static sec *find(img *m, uint32_t type)
{
    for (int i = 0; i < m->count; i++)
        if (m->s[i].type == type) return &m->s[i];
    fprintf(stderr, "make_golden: no section %u\n", type);
    abort();
}

static void set_section(img *m, uint32_t type, const void *data, uint64_t size)
{
    sec *s = find(m, type);
    free(s->data);
    s->data = xmalloc(size);
    memcpy(s->data, data, size);
    s->size = size;
}

static void insert(img *m, int at, uint32_t type, const void *data, uint64_t size)
{
    memmove(&m->s[at + 1], &m->s[at], (size_t)(m->count - at) * sizeof m->s[0]);
    m->count++;
    m->s[at].type = type;
    m->s[at].size = size;
    m->s[at].data = xmalloc(size);
    if (size) memcpy(m->s[at].data, data, size);
}

static int index_of(img *m, uint32_t type) { return (int)(find(m, type) - m->s); }

static void remove_section(img *m, uint32_t type)
{
    int i = index_of(m, type);
    free(m->s[i].data);
    memmove(&m->s[i], &m->s[i + 1], (size_t)(m->count - i - 1) * sizeof m->s[0]);
    m->count--;
}

/* Recompute every in-bounds section checksum, then the header checksum. */
static void fix(uint8_t *d, size_t size)
{
    uint32_t count = rd32(d + 20);
    if (64 + (uint64_t)count * 32 > size) return;
    for (uint32_t i = 0; i < count; i++) {
        uint8_t *e = d + 64 + 32 * i;
        uint64_t off = rd64(e + 8), sz = rd64(e + 16);
        if (off <= size && sz <= size - off) wr64(e + 24, XXH3_64bits(d + off, (size_t)sz));
    }
    wr64(d + 56, XXH3_64bits_withSeed(d + 64, (size_t)count * 32, XXH3_64bits(d, 56)));
}

/* The canonical layout of the spec: table after the header, payloads in table order, each at the
 * next multiple of 64. */
static uint8_t *serialize(const img *m, size_t *size)
{
    uint64_t pos = 64 + 32 * (uint64_t)m->count, offs[64];
    for (int i = 0; i < m->count; i++) {
        offs[i] = (pos + 63) & ~(uint64_t)63;
        pos = offs[i] + m->s[i].size;
    }
    uint8_t *d = xmalloc((size_t)pos);
    memcpy(d, KDRT__FILE_MAGIC, 8);
    wr16(d + 8, m->major);
    wr16(d + 10, m->minor);
    wr32(d + 12, 64);
    wr32(d + 16, m->flags);
    wr32(d + 20, (uint32_t)m->count);
    wr64(d + 24, 64);
    wr64(d + 32, pos);
    for (int i = 0; i < m->count; i++) {
        uint8_t *e = d + 64 + 32 * i;
        wr32(e, m->s[i].type);
        wr32(e + 4, 64);
        wr64(e + 8, offs[i]);
        wr64(e + 16, m->s[i].size);
        if (m->s[i].size) memcpy(d + offs[i], m->s[i].data, m->s[i].size);
    }
    fix(d, (size_t)pos);
    *size = (size_t)pos;
    return d;
}

/* ------------------------------------------------------------------------------------------ */
/* Output                                                                                      */
/* ------------------------------------------------------------------------------------------ */

static const char *out_dir;
static FILE *manifest;
static int written;

static void emit_bytes(const char *file, const char *status, const char *rule, const uint8_t *d, size_t n)
{
    char path[1024];
    snprintf(path, sizeof path, "%s/%s", out_dir, file);
    FILE *f = fopen(path, "wb");
    if (!f || fwrite(d, 1, n, f) != n || fclose(f) != 0) {
        perror(path);
        exit(1);
    }
    /* The generator checks its own claim with the library, so a stale MANIFEST cannot be made. */
    kdrt_tree *t = NULL;
    kdrt_status st = kdrt_tree_load(path, &t);
    kdrt_tree_release(t);
    if (strcmp(kdrt_status_name(st), status) != 0) {
        fprintf(stderr, "make_golden: %s: expected %s, library says %s (%s)\n", file, status,
                kdrt_status_name(st), kdrt_last_error());
        exit(1);
    }
    fprintf(manifest, "%-34s %-19s %s\n", file, status, rule);
    written++;
}

static void emit(const char *file, const char *status, const char *rule, const img *m)
{
    size_t n;
    uint8_t *d = serialize(m, &n);
    emit_bytes(file, status, rule, d, n);
    free(d);
}

/* ------------------------------------------------------------------------------------------ */
/* Scenes                                                                                      */
/* ------------------------------------------------------------------------------------------ */

static void check(kdrt_status s)
{
    if (s != KDRT_OK) {
        fprintf(stderr, "make_golden: %s\n", kdrt_last_error());
        exit(1);
    }
}

/* Identical to make_cube() in tests/unit/test_format.c. */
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
    check(kdrt_scene_create(&s));
    kdrt_material m;
    kdrt_material_init(&m);
    uint32_t red, light_mat;
    m.diffuse[0] = 0.9f;
    check(kdrt_scene_add_material(s, &m, "red", &red));
    m.emission[0] = m.emission[1] = m.emission[2] = 4.0f;
    check(kdrt_scene_add_material(s, &m, "lamp", &light_mat));
    check(kdrt_scene_add_mesh(s, p, 8, f, 6, n, t, red, NULL));
    check(kdrt_scene_add_mesh(s, p, 8, f + 18, 6, NULL, NULL, KDRT_INVALID_ID, NULL));
    kdrt_light l;
    kdrt_light_init(&l);
    l.position[1] = 3.0f;
    check(kdrt_scene_add_light(s, &l, NULL));
    l.type = KDRT_LIGHT_TRIANGLES;
    l.material = light_mat;
    check(kdrt_scene_add_light(s, &l, NULL));
    return s;
}

static uint8_t *saved_image(kdrt_scene *s, size_t *size)
{
    kdrt_build_options o;
    kdrt_build_options_init(&o);
    o.threads = 1;
    /* The cost constants the committed files were written with (the defaults of the day), not
     * today's defaults: regenerating must reproduce them byte for byte. */
    o.cost_traversal = 1.0f;
    o.cost_intersect = 1.5f;
    o.empty_bonus = 0.2f;
    kdrt_tree *t = NULL;
    check(kdrt_tree_build(s, &o, &t));
    char path[1024];
    snprintf(path, sizeof path, "%s/.make_golden.tmp", out_dir);
    check(kdrt_tree_save(t, path));
    kdrt_tree_release(t);
    FILE *f = fopen(path, "rb");
    fseek(f, 0, SEEK_END);
    *size = (size_t)ftell(f);
    fseek(f, 0, SEEK_SET);
    uint8_t *d = xmalloc(*size);
    if (fread(d, 1, *size, f) != *size) abort();
    fclose(f);
    remove(path);
    return d;
}

static uint32_t node_inner(uint32_t axis, uint32_t left) { return (left << 2) | axis; }
static uint32_t node_leaf(uint32_t first) { return (first << 2) | 3u; }
static void put_node(uint8_t *nodes, uint32_t i, uint32_t word, uint32_t bits)
{
    wr32(nodes + 8 * i, word);
    wr32(nodes + 8 * i + 4, bits);
}
static uint32_t fbits(float f) { uint32_t u; memcpy(&u, &f, 4); return u; }

/* Replace the tree of a cube image by hand-made nodes; stats are set to match. */
static void set_tree(img *m, const uint8_t *nodes, uint32_t node_count, const uint32_t *refs,
                     uint32_t ref_count, uint64_t leaves, uint64_t empty, uint32_t max_depth)
{
    set_section(m, KDRT__SEC_NODES, nodes, 8 * (uint64_t)node_count);
    set_section(m, KDRT__SEC_LEAF_REFS, refs, 4 * (uint64_t)ref_count);
    uint8_t *st = find(m, KDRT__SEC_STATS)->data;
    wr64(st, node_count);
    wr64(st + 8, leaves);
    wr64(st + 16, empty);
    wr64(st + 24, ref_count);
    wr32(st + 40, max_depth);
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: make_golden OUTPUT_DIR [CornellBox-Original.obj]\n");
        return 1;
    }
    out_dir = argv[1];
    char mpath[1024];
    snprintf(mpath, sizeof mpath, "%s/MANIFEST", out_dir);
    manifest = fopen(mpath, "w");
    if (!manifest) {
        perror(mpath);
        return 1;
    }
    fprintf(manifest, "# Golden .kdtree files, written by tests/golden/make_golden.c; checked by\n"
                      "# tests/unit/test_format.c. FILE STATUS RULE - how the file was made from a\n"
                      "# valid image (checksums recomputed after the edit unless stated).\n");

    kdrt_scene *cube = make_cube();
    size_t base_size;
    uint8_t *base = saved_image(cube, &base_size);
    kdrt_scene_release(cube);
    img cube_img = parse(base);

    /* ---- valid files ---- */
    emit_bytes("cube.kdtree", "KDRT_OK", "valid - the 12-triangle cube of test_format.c, every optional section", base, base_size);
    if (argc > 2) {
        kdrt_scene *cb = NULL;
        check(kdrt_scene_load(argv[2], NULL, &cb));
        size_t n;
        uint8_t *d = saved_image(cb, &n);
        kdrt_scene_release(cb);
        emit_bytes("cornell-box.kdtree", "KDRT_OK", "valid - CornellBox-Original.obj, 8 materials", d, n);
        free(d);
    }
    /* A hand-made tree: root split x = 0.5, both leaves list all 12 triangles. */
    img hand = clone(&cube_img);
    uint8_t hn[3 * 8];
    uint32_t hr[24];
    for (uint32_t i = 0; i < 24; i++) hr[i] = i % 12;
    put_node(hn, 0, fbits(0.5f), node_inner(0, 1));
    put_node(hn, 1, 12, node_leaf(0));
    put_node(hn, 2, 12, node_leaf(12));
    set_tree(&hand, hn, 3, hr, 24, 2, 0, 1);
    emit("hand-tree.kdtree", "KDRT_OK", "valid - three hand-made nodes (root split x=0.5, two leaves)", &hand);
    {
        /* The format lets leaves share list entries; the loader must not assume they tile. */
        img m = clone(&cube_img);
        uint8_t sn[3 * 8];
        put_node(sn, 0, fbits(0.5f), node_inner(0, 1));
        put_node(sn, 1, 12, node_leaf(0));
        put_node(sn, 2, 12, node_leaf(0));
        set_tree(&m, sn, 3, hr, 12, 2, 0, 1);
        emit("leaf-lists-shared.kdtree", "KDRT_OK",
             "valid - hand-tree.kdtree with both leaves on one list of the 12 triangles", &m);
        drop(&m);
    }
    {
        img m = clone(&cube_img);
        m.minor = KDRT__FILE_MINOR + 1;
        uint8_t extra[100];
        for (int i = 0; i < 100; i++) extra[i] = (uint8_t)i;
        insert(&m, index_of(&m, KDRT__SEC_NODES), 1000, extra, sizeof extra);
        emit("minor-newer-extra-section.kdtree", "KDRT_OK", "compat - minor+1 with an unknown section type 1000 before 'nodes': skipped", &m);
        drop(&m);
        m = clone(&cube_img);
        m.minor = KDRT__FILE_MINOR + 1;
        m.flags = 1u << 16;
        emit("minor-newer-optional-flag.kdtree", "KDRT_OK", "compat - minor+1 with optional header flag bit 16: ignored", &m);
        drop(&m);
    }

    /* ---- header ---- */
    uint8_t *d = xmalloc(base_size + 128);
#define RAW(edit, file, status, rule)                                                          \
    do {                                                                                       \
        memcpy(d, base, base_size);                                                            \
        size_t n = base_size;                                                                  \
        edit;                                                                                  \
        emit_bytes(file, status, rule, d, n);                                                  \
    } while (0)
    RAW(n = 40, "header-too-small.kdtree", "KDRT_ERR_FORMAT", "R1 file shorter than the header - first 40 bytes");
    RAW(memcpy(d, "PK\x03\x04\0\0\0\0", 8), "magic-bad.kdtree", "KDRT_ERR_FORMAT", "R2 magic - replaced by a zip signature");
    RAW(d[0] &= 0x7f, "magic-7bit.kdtree", "KDRT_ERR_FORMAT", "R2 magic - bit 7 of byte 0 cleared, as a 7-bit channel does");
    {
        /* A text-mode transfer turning CRLF into LF everywhere. */
        memcpy(d, base, base_size);
        size_t w = 0;
        for (size_t i = 0; i < base_size; i++)
            if (!(base[i] == '\r' && i + 1 < base_size && base[i + 1] == '\n')) d[w++] = base[i];
        emit_bytes("magic-crlf-to-lf.kdtree", "KDRT_ERR_FORMAT", "R2 magic - every CR LF replaced by LF (text-mode transfer)", d, w);
    }
    RAW(wr16(d + 8, KDRT__FILE_MAJOR + 1), "version-major-newer.kdtree", "KDRT_ERR_VERSION", "R3 major version - 2 (header checksum not updated: the layout of another major is unknown)");
    RAW(wr16(d + 8, 0), "version-major-zero.kdtree", "KDRT_ERR_VERSION", "R3 major version - 0");
    RAW((wr32(d + 12, 128), fix(d, n)), "header-size.kdtree", "KDRT_ERR_FORMAT", "R4 header size - 128");
    RAW((wr64(d + 24, 128), fix(d, n)), "table-offset.kdtree", "KDRT_ERR_FORMAT", "R4 section table offset - 128");
    RAW((wr32(d + 20, 0), fix(d, n)), "section-count-zero.kdtree", "KDRT_ERR_FORMAT", "R4 section count - 0");
    RAW(wr32(d + 20, 5000), "section-count-huge.kdtree", "KDRT_ERR_FORMAT", "R4 section count - 5000 (> 1024)");
    RAW(wr32(d + 20, 1000), "table-beyond-file.kdtree", "KDRT_ERR_FORMAT", "R4 section table - 1000 entries, beyond the file");
    RAW(d[56] ^= 1, "header-checksum.kdtree", "KDRT_ERR_CHECKSUM", "R5 header checksum - bit 0 of the stored checksum flipped");
    RAW(n -= 64, "truncated.kdtree", "KDRT_ERR_FORMAT", "R6 file size - last 64 bytes cut off");
    RAW((memset(d + n, 0, 64), n += 64), "extended.kdtree", "KDRT_ERR_FORMAT", "R6 file size - 64 zero bytes appended");
    RAW((d[40] = 1, fix(d, n)), "header-reserved.kdtree", "KDRT_ERR_FORMAT", "R7 reserved header bytes - byte 40 = 1");
    RAW((wr32(d + 16, 1), fix(d, n)), "flags-required.kdtree", "KDRT_ERR_FORMAT", "R8 required flags - bit 0 set");
    RAW((wr32(d + 16, 1u << 16), fix(d, n)), "flags-optional-same-minor.kdtree", "KDRT_ERR_FORMAT", "R8 optional flags - bit 16 set in a 1.0 file");

    /* ---- section table ---- */
    uint8_t *e0 = d + 64, *e1 = d + 96;
    uint32_t count = rd32(base + 20);
    uint8_t *elast = d + 64 + 32 * (count - 1);
    RAW((wr32(e0 + 4, 32), fix(d, n)), "section-alignment.kdtree", "KDRT_ERR_FORMAT", "R9 alignment field - 32 in the first entry");
    RAW((wr64(e0 + 8, rd64(e0 + 8) + 4), fix(d, n)), "section-offset-unaligned.kdtree", "KDRT_ERR_FORMAT", "R9 offset - first payload offset + 4");
    RAW((wr64(elast + 16, rd64(elast + 16) + 4096), fix(d, n)), "section-beyond-file.kdtree", "KDRT_ERR_FORMAT", "R10 bounds - last section size + 4096");
    RAW((wr64(e1 + 8, rd64(e0 + 8)), fix(d, n)), "section-overlap.kdtree", "KDRT_ERR_FORMAT", "R11 overlap - second entry's offset set to the first's");
    {
        uint64_t table_end = 64 + 32 * (uint64_t)count;
        RAW((d[table_end] = 1, fix(d, n)), "padding-nonzero.kdtree", "KDRT_ERR_FORMAT", "R12 padding - first byte after the table = 1");
    }
    RAW((wr64(d + 32, n + 64), memset(d + n, 0, 64), n += 64, fix(d, n)), "trailing-bytes.kdtree", "KDRT_ERR_FORMAT", "R13 trailing bytes - 64 zero bytes appended, header file size updated");
    {
        img m = clone(&cube_img);
        insert(&m, index_of(&m, KDRT__SEC_NODES), 1000, "x", 1);
        emit("section-unknown-same-minor.kdtree", "KDRT_ERR_FORMAT", "R14 unknown type - section type 1000 in a 1.0 file", &m);
        drop(&m);
        m = clone(&cube_img);
        sec p = *find(&m, KDRT__SEC_PARAMS);
        insert(&m, m.count, KDRT__SEC_PARAMS, p.data, p.size);
        emit("section-duplicate.kdtree", "KDRT_ERR_FORMAT", "R15 duplicate - a second 'params' section at the end", &m);
        drop(&m);
        m = clone(&cube_img);
        sec t = m.s[0];
        m.s[0] = m.s[1];
        m.s[1] = t;
        emit("section-order.kdtree", "KDRT_ERR_FORMAT", "R16 order - 'stats' before 'params'", &m);
        drop(&m);
    }
    {
        uint64_t voff = 0;
        for (uint32_t i = 0; i < count; i++)
            if (rd32(base + 64 + 32 * i) == KDRT__SEC_VERTICES) voff = rd64(base + 64 + 32 * i + 8);
        RAW(d[voff + 5] ^= 0x10, "section-checksum.kdtree", "KDRT_ERR_CHECKSUM", "R17 section checksum - bit 4 of byte 5 of 'vertices' flipped");
    }

    /* ---- section sizes ---- */
#define EDIT(file, status, rule, body)                                                         \
    do {                                                                                       \
        img m = clone(&cube_img);                                                              \
        body;                                                                                  \
        emit(file, status, rule, &m);                                                          \
        drop(&m);                                                                              \
    } while (0)
#define EDIT_HAND(file, status, rule, body)                                                    \
    do {                                                                                       \
        img m = clone(&hand);                                                                  \
        body;                                                                                  \
        emit(file, status, rule, &m);                                                          \
        drop(&m);                                                                              \
    } while (0)
    EDIT("section-missing.kdtree", "KDRT_ERR_FORMAT", "R18 required - 'nodes' removed", remove_section(&m, KDRT__SEC_NODES));
    EDIT("section-fixed-size.kdtree", "KDRT_ERR_FORMAT", "R19 fixed size - 'params' 64 bytes", {
        uint8_t z[64] = {0};
        memcpy(z, find(&m, KDRT__SEC_PARAMS)->data, 32);
        set_section(&m, KDRT__SEC_PARAMS, z, 64);
    });
    EDIT("section-record-multiple.kdtree", "KDRT_ERR_FORMAT", "R19 record size - 'vertices' 4 bytes longer", {
        sec *s = find(&m, KDRT__SEC_VERTICES);
        uint8_t *z = xmalloc(s->size + 4);
        memcpy(z, s->data, s->size);
        set_section(&m, KDRT__SEC_VERTICES, z, s->size + 4);
        free(z);
    });
    EDIT("section-optional-empty.kdtree", "KDRT_ERR_FORMAT", "R20 optional present but empty - 'normals' of size 0",
         set_section(&m, KDRT__SEC_NORMALS, "", 0));
    EDIT("per-triangle-count.kdtree", "KDRT_ERR_FORMAT", "R21 per-triangle sections - 'tri_material' one record short",
         find(&m, KDRT__SEC_TRI_MATERIAL)->size -= 4);
    EDIT("nodes-empty.kdtree", "KDRT_ERR_FORMAT", "R22 nodes - 'nodes' of size 0", set_section(&m, KDRT__SEC_NODES, "", 0));

    /* ---- small sections ---- */
    EDIT("params-reserved.kdtree", "KDRT_ERR_FORMAT", "R23 params - reserved byte 24 = 1", find(&m, KDRT__SEC_PARAMS)->data[24] = 1);
    EDIT("params-layout-unknown.kdtree", "KDRT_ERR_FORMAT", "R23 params - triangle layout 7", wr32(find(&m, KDRT__SEC_PARAMS)->data + 20, 7));
    EDIT("params-layout-other.kdtree", "KDRT_ERR_UNSUPPORTED", "R23 params - triangle layout 1 (projection) in a watertight build",
         wr32(find(&m, KDRT__SEC_PARAMS)->data + 20, 1));
    EDIT("stats-reserved.kdtree", "KDRT_ERR_FORMAT", "R24 stats - reserved field = 1", wr32(find(&m, KDRT__SEC_STATS)->data + 44, 1));
    EDIT("stats-build-seconds.kdtree", "KDRT_ERR_FORMAT", "R24 stats - build_seconds 1.5", {
        double x = 1.5;
        memcpy(find(&m, KDRT__SEC_STATS)->data + 72, &x, 8);
    });
    EDIT("bounds-nan.kdtree", "KDRT_ERR_FORMAT", "R25 bounds - min x NaN", wrf32(find(&m, KDRT__SEC_BOUNDS)->data, NAN));
    EDIT("bounds-inverted.kdtree", "KDRT_ERR_FORMAT", "R25 bounds - min x 2 > max x 1", wrf32(find(&m, KDRT__SEC_BOUNDS)->data, 2.0f));
    EDIT("bounds-reserved.kdtree", "KDRT_ERR_FORMAT", "R25 bounds - reserved byte 24 = 1", find(&m, KDRT__SEC_BOUNDS)->data[24] = 1);
    EDIT("scene-hash-reserved.kdtree", "KDRT_ERR_FORMAT", "R26 scene_hash - reserved field = 1", find(&m, KDRT__SEC_SCENE_HASH)->data[8] = 1);

    /* ---- geometry, materials, lights ---- */
    EDIT("vertex-nonfinite.kdtree", "KDRT_ERR_FORMAT", "R27 finite - vertex 3 y = +inf", wrf32(find(&m, KDRT__SEC_VERTICES)->data + 40, INFINITY));
    EDIT("normal-nonfinite.kdtree", "KDRT_ERR_FORMAT", "R27 finite - normal 0 x = NaN", wrf32(find(&m, KDRT__SEC_NORMALS)->data, NAN));
    EDIT("texcoord-nonfinite.kdtree", "KDRT_ERR_FORMAT", "R27 finite - texcoord 1 u = -inf", wrf32(find(&m, KDRT__SEC_TEXCOORDS)->data + 8, -INFINITY));
    EDIT("tri-vertex-range.kdtree", "KDRT_ERR_FORMAT", "R28 indices - triangle 2 vertex index = vertex count",
         wr32(find(&m, KDRT__SEC_TRI_VERTEX)->data + 24, (uint32_t)(find(&m, KDRT__SEC_VERTICES)->size / 12)));
    EDIT("tri-vertex-invalid.kdtree", "KDRT_ERR_FORMAT", "R28 indices - triangle 0 vertex index 0xffffffff (not allowed for vertices)",
         wr32(find(&m, KDRT__SEC_TRI_VERTEX)->data, 0xffffffffu));
    EDIT("tri-normal-range.kdtree", "KDRT_ERR_FORMAT", "R28 indices - triangle 0 normal index 1000", wr32(find(&m, KDRT__SEC_TRI_NORMAL)->data, 1000));
    EDIT("tri-texcoord-range.kdtree", "KDRT_ERR_FORMAT", "R28 indices - triangle 0 texcoord index 1000", wr32(find(&m, KDRT__SEC_TRI_TEXCOORD)->data, 1000));
    EDIT("tri-material-range.kdtree", "KDRT_ERR_FORMAT", "R28 indices - triangle 0 material index 2 (2 materials)", wr32(find(&m, KDRT__SEC_TRI_MATERIAL)->data, 2));
    EDIT("material-nonfinite.kdtree", "KDRT_ERR_FORMAT", "R29 materials - material 0 shininess NaN", wrf32(find(&m, KDRT__SEC_MATERIALS)->data + 60, NAN));
    EDIT("material-reserved.kdtree", "KDRT_ERR_FORMAT", "R29 materials - reserved byte 88 of material 1 = 1", find(&m, KDRT__SEC_MATERIALS)->data[96 + 88] = 1);
    EDIT("material-name-offset.kdtree", "KDRT_ERR_FORMAT", "R29 materials - material 1 name offset 0 (names must follow each other)",
         wr32(find(&m, KDRT__SEC_MATERIALS)->data + 96 + 80, 0));
    EDIT("material-name-empty.kdtree", "KDRT_ERR_FORMAT", "R29 materials - material 0 name length 0", wr32(find(&m, KDRT__SEC_MATERIALS)->data + 84, 0));
    EDIT("material-name-unterminated.kdtree", "KDRT_ERR_FORMAT", "R29 materials - material 1 name length 100, past the names",
         wr32(find(&m, KDRT__SEC_MATERIALS)->data + 96 + 84, 100));
    EDIT("material-name-nul.kdtree", "KDRT_ERR_FORMAT", "R29 materials - NUL inside the name of material 0 ('r\\0d')",
         find(&m, KDRT__SEC_MATERIAL_NAMES)->data[1] = 0);
    EDIT("material-names-extra.kdtree", "KDRT_ERR_FORMAT", "R29 materials - 'material_names' has 3 extra bytes", {
        sec *s = find(&m, KDRT__SEC_MATERIAL_NAMES);
        uint8_t z[64] = {0};
        memcpy(z, s->data, s->size);
        set_section(&m, KDRT__SEC_MATERIAL_NAMES, z, s->size + 3);
    });
    EDIT("light-type.kdtree", "KDRT_ERR_FORMAT", "R30 lights - light 0 type 9", wr32(find(&m, KDRT__SEC_LIGHTS)->data, 9));
    EDIT("light-nonfinite.kdtree", "KDRT_ERR_FORMAT", "R30 lights - light 0 intensity +inf", wrf32(find(&m, KDRT__SEC_LIGHTS)->data + 68, INFINITY));
    EDIT("light-attenuation.kdtree", "KDRT_ERR_FORMAT", "R30 lights - light 0 attenuation 0 0 0", wrf32(find(&m, KDRT__SEC_LIGHTS)->data + 72, 0.0f));
    EDIT("light-material-range.kdtree", "KDRT_ERR_FORMAT", "R30 lights - triangle light 1 material 5 (2 materials)", wr32(find(&m, KDRT__SEC_LIGHTS)->data + 96 + 4, 5));
    EDIT("light-reserved.kdtree", "KDRT_ERR_FORMAT", "R30 lights - reserved byte 92 of light 0 = 1", find(&m, KDRT__SEC_LIGHTS)->data[92] = 1);
    EDIT("light-spot-direction.kdtree", "KDRT_ERR_FORMAT", "R30 lights - light 0 made a spot (type 1) with direction 0 0 0",
         (wr32(find(&m, KDRT__SEC_LIGHTS)->data, 1), wrf32(find(&m, KDRT__SEC_LIGHTS)->data + 24, 0.0f)));
    EDIT("light-area-no-area.kdtree", "KDRT_ERR_FORMAT", "R30 lights - light 0 made an area light (type 2) with zero edges",
         wr32(find(&m, KDRT__SEC_LIGHTS)->data, 2));
    EDIT("tri-data-mismatch.kdtree", "KDRT_ERR_FORMAT", "R31 triangle records - record 4 vertex 0 x moved by one ulp", {
        uint8_t *p = find(&m, KDRT__SEC_TRI_DATA)->data + 4 * 48;
        wr32(p, rd32(p) + 1);
    });

    /* ---- tree ---- */
    EDIT_HAND("leaf-ref-range.kdtree", "KDRT_ERR_FORMAT", "R32 leaf refs - entry 3 = 12 (12 triangles)", wr32(find(&m, KDRT__SEC_LEAF_REFS)->data + 12, 12));
    EDIT_HAND("leaf-list-range.kdtree", "KDRT_ERR_FORMAT", "R33 leaf list - node 2 lists 13 triangles from entry 12 (24 entries)",
              wr32(find(&m, KDRT__SEC_NODES)->data + 16, 13));
    EDIT_HAND("split-nan.kdtree", "KDRT_ERR_FORMAT", "R34 split - root split NaN", wrf32(find(&m, KDRT__SEC_NODES)->data, NAN));
    EDIT_HAND("split-outside.kdtree", "KDRT_ERR_FORMAT", "R34 split - root split x = 1.5 outside [0, 1]", wrf32(find(&m, KDRT__SEC_NODES)->data, 1.5f));
    EDIT_HAND("child-cycle.kdtree", "KDRT_ERR_FORMAT", "R35 children - root's left child 0 (itself: a cycle)",
              wr32(find(&m, KDRT__SEC_NODES)->data + 4, node_inner(0, 0)));
    EDIT_HAND("child-beyond.kdtree", "KDRT_ERR_FORMAT", "R35 children - root's children 2 and 3 (3 nodes)",
              wr32(find(&m, KDRT__SEC_NODES)->data + 4, node_inner(0, 2)));
    {
        /* A chain of 65 inner nodes, each with an empty left leaf: the last leaf is at depth 65. */
        const uint32_t inner = KDRT__FILE_MAX_DEPTH + 1, n = 2 * inner + 1;
        uint8_t *nodes = xmalloc(8 * n);
        uint32_t refs[12];
        for (uint32_t i = 0; i < 12; i++) refs[i] = i;
        for (uint32_t k = 0; k < inner; k++) {
            put_node(nodes, 2 * k, fbits(0.0f), node_inner(0, 2 * k + 1));
            put_node(nodes, 2 * k + 1, 0, node_leaf(0));
        }
        put_node(nodes, n - 1, 12, node_leaf(0));
        img m = clone(&hand);
        set_tree(&m, nodes, n, refs, 12, inner + 1, inner, inner);
        emit("depth-65.kdtree", "KDRT_ERR_FORMAT", "R36 depth - a chain of 65 inner nodes (leaf at depth 65 > 64)", &m);
        drop(&m);
        /* The same chain one shorter is valid. */
        const uint32_t inner2 = KDRT__FILE_MAX_DEPTH, n2 = 2 * inner2 + 1;
        for (uint32_t k = 0; k < inner2; k++) {
            put_node(nodes, 2 * k, fbits(0.0f), node_inner(0, 2 * k + 1));
            put_node(nodes, 2 * k + 1, 0, node_leaf(0));
        }
        put_node(nodes, n2 - 1, 12, node_leaf(0));
        m = clone(&hand);
        set_tree(&m, nodes, n2, refs, 12, inner2 + 1, inner2, inner2);
        emit("depth-64.kdtree", "KDRT_OK", "valid - a chain of 64 inner nodes (deepest leaf at depth 64, the limit)", &m);
        drop(&m);
        free(nodes);
    }
    {
        /* Nodes 1 and 2 both claim children 3 and 4. */
        uint8_t nodes[5 * 8];
        uint32_t refs[12];
        for (uint32_t i = 0; i < 12; i++) refs[i] = i;
        put_node(nodes, 0, fbits(0.5f), node_inner(0, 1));
        put_node(nodes, 1, fbits(0.5f), node_inner(1, 3));
        put_node(nodes, 2, fbits(0.5f), node_inner(1, 3));
        put_node(nodes, 3, 12, node_leaf(0));
        put_node(nodes, 4, 12, node_leaf(0));
        img m = clone(&hand);
        set_tree(&m, nodes, 5, refs, 12, 4, 0, 2);
        emit("two-parents.kdtree", "KDRT_ERR_FORMAT", "R37 one parent - nodes 1 and 2 both have children 3 and 4", &m);
        drop(&m);
    }
    EDIT_HAND("unreachable-node.kdtree", "KDRT_ERR_FORMAT", "R38 reachable - a fourth node (a leaf) nobody points to", {
        uint8_t nodes[4 * 8];
        memcpy(nodes, find(&m, KDRT__SEC_NODES)->data, 24);
        put_node(nodes, 3, 0, node_leaf(0));
        set_section(&m, KDRT__SEC_NODES, nodes, 32);
        wr64(find(&m, KDRT__SEC_STATS)->data, 4);
    });
    EDIT_HAND("stats-mismatch.kdtree", "KDRT_ERR_FORMAT", "R39 stats - leaf_count 3 (the nodes have 2 leaves)", wr64(find(&m, KDRT__SEC_STATS)->data + 8, 3));
    EDIT_HAND("stats-max-depth.kdtree", "KDRT_ERR_FORMAT", "R39 stats - max_depth 5 (the deepest leaf is at 1)", wr32(find(&m, KDRT__SEC_STATS)->data + 40, 5));
    EDIT("scene-hash-mismatch.kdtree", "KDRT_ERR_CHECKSUM", "R40 scene hash - stored hash + 1", {
        uint8_t *h = find(&m, KDRT__SEC_SCENE_HASH)->data;
        wr64(h, rd64(h) + 1);
    });

    fclose(manifest);
    free(d);
    free(base);
    drop(&cube_img);
    drop(&hand);
    fprintf(stderr, "make_golden: wrote %d files and %s\n", written, mpath);
    return 0;
}
