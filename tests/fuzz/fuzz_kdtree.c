/* fuzz_kdtree.c - libFuzzer target for the .kdtree loader (lib/io/kdtree_file.c).
 *
 * Random bytes almost never pass the XXH3 checksums, which would keep the fuzzer at the door, so
 * each input is checked twice: as given, in memory (kdrt__file_check), and after this harness has
 * recomputed the scene hash, every section checksum and the header checksum wherever the input's
 * own table lets it (what a malicious writer would do), through the public kdrt_tree_load() on a
 * file. A tree that loads is queried, described, saved and loaded again: whatever the verifier
 * accepts must be safe to traverse and must round-trip. */
#include "io/kdtree_file.h"

#include "fuzz_util.h"

#include <xxhash.h>

static char in_path[512], out_path[512];

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    fuzz_make_dir("kdtree");
    fuzz_path(in_path, sizeof in_path, "in.kdtree");
    fuzz_path(out_path, sizeof out_path, "out.kdtree");
    fuzz_remember("in.kdtree");
    fuzz_remember("out.kdtree");
    return 0;
}

static uint32_t rd32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}
static uint64_t rd64(const uint8_t *p) { return rd32(p) | (uint64_t)rd32(p + 4) << 32; }
static void wr64(uint8_t *p, uint64_t v)
{
    for (int i = 0; i < 8; i++) p[i] = (uint8_t)(v >> (8 * i));
}

/* Recompute what the spec's checksums would be for this (possibly nonsensical) layout. */
static void fix_checksums(uint8_t *d, size_t size)
{
    if (size < KDRT__FILE_HEADER_SIZE || memcmp(d, KDRT__FILE_MAGIC, 8) != 0) return;
    uint32_t count = rd32(d + 20);
    uint64_t table = rd64(d + 24);
    if (count > KDRT__FILE_MAX_SECTIONS || table > size || (size - table) / 32 < count) return;
    uint8_t *e = d + table;
    /* Scene hash (spec "Scene hash"): types 5..11, 13, 14 in order, first entry of each type. */
    static const uint32_t hashed[] = {5, 6, 7, 8, 9, 10, 11, 13, 14};
    XXH3_state_t *st = XXH3_createState();
    if (!st) abort();
    XXH3_64bits_reset(st);
    uint8_t *hash_payload = NULL;
    for (size_t h = 0; h < sizeof hashed / sizeof hashed[0]; h++) {
        const uint8_t *payload = NULL;
        uint64_t psize = 0;
        bool present = false;
        for (uint32_t i = 0; i < count && !present; i++) {
            uint64_t off = rd64(e + 32 * i + 8), sz = rd64(e + 32 * i + 16);
            if (rd32(e + 32 * i) == hashed[h] && off <= size && sz <= size - off) {
                present = true;
                payload = d + off;
                psize = sz;
            }
        }
        uint8_t head[16];
        memset(head, 0, sizeof head);
        head[0] = (uint8_t)hashed[h];
        head[4] = present;
        wr64(head + 8, psize);
        XXH3_64bits_update(st, head, sizeof head);
        if (psize) XXH3_64bits_update(st, payload, (size_t)psize);
    }
    for (uint32_t i = 0; i < count; i++) {
        uint64_t off = rd64(e + 32 * i + 8), sz = rd64(e + 32 * i + 16);
        if (rd32(e + 32 * i) == KDRT__SEC_SCENE_HASH && off <= size && sz >= 8 && sz <= size - off)
            hash_payload = d + off;
    }
    if (hash_payload) wr64(hash_payload, XXH3_64bits_digest(st));
    XXH3_freeState(st);
    for (uint32_t i = 0; i < count; i++) {
        uint64_t off = rd64(e + 32 * i + 8), sz = rd64(e + 32 * i + 16);
        if (off <= size && sz <= size - off) wr64(e + 32 * i + 24, XXH3_64bits(d + off, (size_t)sz));
    }
    wr64(d + 56, XXH3_64bits_withSeed(e, 32 * (size_t)count, XXH3_64bits(d, 56)));
}

static const kdrt_status allowed[] = {KDRT_ERR_FORMAT, KDRT_ERR_VERSION, KDRT_ERR_CHECKSUM,
                                      KDRT_ERR_UNSUPPORTED, KDRT_ERR_IO};

static void describe(void)
{
    char small[64];
    size_t needed = 0;
    kdrt_status st = kdrt_tree_file_info(in_path, 0, small, sizeof small, &needed);
    if (st != KDRT_OK || strlen(small) >= sizeof small || needed == 0) abort();
    char *big = malloc(needed);
    if (!big) abort();
    if (kdrt_tree_file_info(in_path, KDRT_FILE_INFO_JSON, big, needed, &needed) != KDRT_OK) abort();
    if (strlen(big) + 1 > needed) abort();
    free(big);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    /* 64-byte aligned copy: the verifier requires aligned sections relative to the start, as an
     * mmap gives. */
    size_t cap = (size + 63) & ~(size_t)63;
    uint8_t *buf = aligned_alloc(64, cap ? cap : 64);
    if (!buf) abort();
    if (size) memcpy(buf, data, size);
    kdrt__file_view view;
    kdrt_status st = kdrt__file_check(buf, size, "raw", &view);
    fuzz_check_status(st, allowed, 5);

    fix_checksums(buf, size);
    fuzz_write(in_path, buf, size);
    free(buf);
    kdrt_tree *tree = NULL;
    st = kdrt_tree_load(in_path, &tree);
    fuzz_check_status(st, allowed, 5);
    if (st) {
        if (tree) abort();
        if (kdrt_tree_verify_file(in_path) != st) abort();
        return 0;
    }
    if (kdrt_tree_verify_file(in_path) != KDRT_OK) abort();
    kdrt_tree_stats stats;
    if (kdrt_tree_get_stats(tree, &stats) != KDRT_OK) abort();
    fuzz_query(tree);
    describe();
    uint64_t h1, h2;
    if (kdrt_tree_scene_hash(tree, &h1) != KDRT_OK) abort();
    if (kdrt_tree_save(tree, out_path) != KDRT_OK) {
        fprintf(stderr, "fuzz: save of a loaded tree failed: %s\n", kdrt_last_error());
        abort();
    }
    kdrt_tree *again = NULL;
    if (kdrt_tree_load(out_path, &again) != KDRT_OK) {
        fprintf(stderr, "fuzz: reload of a saved tree failed: %s\n", kdrt_last_error());
        abort();
    }
    if (kdrt_tree_scene_hash(again, &h2) != KDRT_OK || h1 != h2) abort();
    kdrt_tree_release(again);
    kdrt_tree_release(tree);
    return 0;
}
