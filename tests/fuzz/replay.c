/* replay.c - run a libFuzzer target's entry points over files, without libFuzzer.
 *
 * Linked with one of fuzz_obj.c, fuzz_mtl.c, fuzz_kdtree.c into fuzz_replay_{obj,mtl,kdtree}
 * (tests/fuzz/meson.build), which the test suite runs over the checked-in regressions, the golden
 * files and the test data: the harnesses then compile and pass in every build, the sanitizer
 * builds included, and not only where clang's fuzzer runtime is installed (scripts/fuzz.sh).
 *
 * usage: fuzz_replay_TARGET FILE...   exit 0 when every input ran (a harness aborts on a finding) */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* The whole file into a malloc'ed buffer of exactly its size (as libFuzzer passes it, so ASan
 * sees reads past the end); NULL when it cannot be read. */
static uint8_t *slurp(const char *path, size_t *size)
{
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    size_t cap = 4096, n = 0;
    uint8_t *buf = malloc(cap);
    for (size_t got; buf && (got = fread(buf + n, 1, cap - n, f)) > 0;) {
        n += got;
        if (n == cap) {
            uint8_t *grown = realloc(buf, cap *= 2);
            if (!grown) free(buf);
            buf = grown;
        }
    }
    int bad = ferror(f);
    fclose(f);
    if (!buf || bad) {
        free(buf);
        return NULL;
    }
    uint8_t *exact = malloc(n ? n : 1);
    if (exact) memcpy(exact, buf, n);
    free(buf);
    *size = n;
    return exact;
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: %s FILE...\n", argv[0]);
        return 2;
    }
    LLVMFuzzerInitialize(&argc, &argv);
    for (int i = 1; i < argc; i++) {
        size_t size = 0;
        uint8_t *data = slurp(argv[i], &size);
        if (!data) {
            fprintf(stderr, "%s: cannot read %s\n", argv[0], argv[i]);
            return 1;
        }
        LLVMFuzzerTestOneInput(data, size);
        free(data);
        printf("ok %s (%zu bytes)\n", argv[i], size);
    }
    return 0;
}
