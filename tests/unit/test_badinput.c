/* test_badinput.c - the bad-input table of docs/bad-input.md: for each kind of bad input, the
 * status and message a user gets, that nothing crashes, and that no partial output file is left.
 * Rows already covered elsewhere (OBJ syntax errors in test_obj.c, .kdtree rule violations in
 * test_format.c) are named in the table and not repeated here.
 *
 * Also: NULL handles and NULL out-pointers to every public function (with a check, against
 * include/kdrt.h, that the list below names every KDRT_API function), the fuzz regression inputs
 * of tests/fuzz/regressions, and OBJ lines of 4 GB streamed through a FIFO (set
 * KDRT_TEST_HUGE_LINES=0 to skip those: they read 8 GB through a pipe). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>
#include <ctype.h>
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "io/text.h"
#include "kdrt.h"
#include "testutil.h"

/* ------------------------------------------------------------------------------------------ */
/* Helpers                                                                                     */
/* ------------------------------------------------------------------------------------------ */

static const char *tmp_path(const char *name)
{
    static char buf[8][700];
    static int slot;
    char *p = buf[slot++ & 7];
    snprintf(p, sizeof buf[0], "%s/%s", kdrt_test_tmpdir(), name);
    return p;
}

static void write_bytes(const char *path, const void *data, size_t size)
{
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    if (size) assert_int_equal(fwrite(data, 1, size, f), size);
    assert_int_equal(fclose(f), 0);
}

static void write_text(const char *path, const char *text) { write_bytes(path, text, strlen(text)); }

static bool contains(const char *haystack, const char *needle)
{
    if (!strstr(haystack, needle)) {
        print_error("message \"%s\" lacks \"%s\"\n", haystack, needle);
        return false;
    }
    return true;
}

/* Entries of a directory other than . and .. */
static int dir_entries(const char *dir)
{
    DIR *d = opendir(dir);
    assert_non_null(d);
    int n = 0;
    for (struct dirent *e; (e = readdir(d));)
        if (strcmp(e->d_name, ".") && strcmp(e->d_name, "..")) n++;
    closedir(d);
    return n;
}

static const char *fresh_dir(const char *name)
{
    const char *p = tmp_path(name);
    assert_int_equal(mkdir(p, 0755), 0);
    return p;
}

/* Two triangles in the z = 0 plane. */
static kdrt_scene *small_scene(void)
{
    static const float pos[] = {0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0};
    static const uint32_t idx[] = {0, 1, 2, 1, 3, 2};
    kdrt_scene *s = NULL;
    assert_int_equal(kdrt_scene_create(&s), KDRT_OK);
    assert_int_equal(kdrt_scene_add_mesh(s, pos, 4, idx, 2, NULL, NULL, KDRT_INVALID_ID, NULL), KDRT_OK);
    return s;
}

static kdrt_tree *small_tree(void)
{
    kdrt_scene *s = small_scene();
    kdrt_tree *t = NULL;
    kdrt_build_options o;
    kdrt_build_options_init(&o);
    o.threads = 1;
    assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_OK);
    kdrt_scene_release(s);
    return t;
}

static kdrt_camera *small_camera(uint32_t w, uint32_t h)
{
    const float eye[3] = {0.5f, 0.5f, 2}, at[3] = {0.5f, 0.5f, 0}, up[3] = {0, 1, 0};
    kdrt_camera *c = NULL;
    assert_int_equal(kdrt_camera_create(eye, at, up, 60, w, h, &c), KDRT_OK);
    return c;
}

static kdrt_status load_obj(const char *path, kdrt_scene **out)
{
    *out = (kdrt_scene *)1; /* must come back NULL on failure */
    kdrt_status st = kdrt_scene_load(path, NULL, out);
    if (st) assert_null(*out);
    return st;
}

static kdrt_status load_tree(const char *path)
{
    kdrt_tree *t = (kdrt_tree *)1;
    kdrt_status st = kdrt_tree_load(path, &t);
    if (st) {
        assert_null(t);
        assert_int_equal(kdrt_tree_verify_file(path), st);
    } else {
        kdrt_tree_release(t);
    }
    return st;
}

/* ------------------------------------------------------------------------------------------ */
/* Empty, garbage, directories, missing and unreadable files                                   */
/* ------------------------------------------------------------------------------------------ */

static void test_empty_files(void **state)
{
    (void)state;
    /* An empty OBJ is an empty scene (test_obj: test_empty_file_is_empty_scene); it cannot be
     * indexed or rendered, and says so. */
    const char *obj = tmp_path("empty.obj");
    write_text(obj, "");
    kdrt_scene *s;
    assert_int_equal(load_obj(obj, &s), KDRT_OK);
    kdrt_tree *t = NULL;
    kdrt_status st = kdrt_tree_build(s, NULL, &t);
    if (st == KDRT_OK) {
        /* an empty tree answers every ray with a miss */
        kdrt_ray r = {{0, 0, 1}, 0, {0, 0, -1}, INFINITY};
        kdrt_hit h;
        assert_int_equal(kdrt_tree_intersect(t, &r, &h), KDRT_OK);
        assert_int_equal(h.prim, KDRT_INVALID_ID);
        kdrt_tree_release(t);
    } else {
        assert_int_equal(st, KDRT_ERR_INVALID_ARGUMENT);
        assert_null(t);
    }
    kdrt_camera *c = small_camera(8, 8);
    assert_int_equal(kdrt_camera_fit_scene(c, s), KDRT_ERR_INVALID_ARGUMENT);
    assert_true(contains(kdrt_last_error(), "triangle"));
    kdrt_camera_release(c);
    kdrt_scene_release(s);

    /* An empty MTL defines no materials; its usemtl names warn and use the default. */
    const char *dir = fresh_dir("empty-mtl");
    char o[800], m[800];
    snprintf(o, sizeof o, "%s/a.obj", dir);
    snprintf(m, sizeof m, "%s/a.mtl", dir);
    write_text(m, "");
    write_text(o, "mtllib a.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl red\nf 1 2 3\n");
    assert_int_equal(load_obj(o, &s), KDRT_OK);
    kdrt_scene_info info;
    assert_int_equal(kdrt_scene_get_info(s, &info), KDRT_OK);
    assert_int_equal(info.material_count, 0);
    assert_int_equal(info.warning_count, 1);
    kdrt_scene_release(s);

    /* An empty .kdtree file */
    const char *kd = tmp_path("empty.kdtree");
    write_text(kd, "");
    assert_int_equal(load_tree(kd), KDRT_ERR_FORMAT);
    assert_true(contains(kdrt_last_error(), "empty.kdtree"));
}

static void fill_garbage(uint8_t *d, size_t n, uint32_t seed)
{
    for (size_t i = 0; i < n; i++) {
        seed = seed * 1664525u + 1013904223u;
        d[i] = (uint8_t)(seed >> 24);
    }
}

static void test_binary_garbage(void **state)
{
    (void)state;
    static uint8_t junk[65536];
    fill_garbage(junk, sizeof junk, 7);
    /* MTL (the OBJ case is test_obj: test_error_binary_garbage) */
    const char *dir = fresh_dir("garbage-mtl");
    char o[800], m[800];
    snprintf(o, sizeof o, "%s/a.obj", dir);
    snprintf(m, sizeof m, "%s/a.mtl", dir);
    write_bytes(m, junk, sizeof junk);
    write_text(o, "mtllib a.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
    kdrt_scene *s;
    assert_int_equal(load_obj(o, &s), KDRT_ERR_PARSE);
    assert_true(contains(kdrt_last_error(), "a.mtl:"));

    /* .kdtree: random bytes, and random bytes behind a valid magic number */
    const char *kd = tmp_path("garbage.kdtree");
    write_bytes(kd, junk, sizeof junk);
    assert_int_equal(load_tree(kd), KDRT_ERR_FORMAT);
    assert_true(contains(kdrt_last_error(), "magic"));
    memcpy(junk, "\x89KDT\r\n\x1a\n\x01\x00", 10);
    write_bytes(kd, junk, sizeof junk);
    kdrt_status st = load_tree(kd);
    assert_true(st == KDRT_ERR_FORMAT || st == KDRT_ERR_CHECKSUM);

    /* gzip magic followed by garbage, and a gzip stream cut short */
    const char *gz = tmp_path("garbage.obj.gz");
    junk[0] = 0x1f;
    junk[1] = 0x8b;
    write_bytes(gz, junk, 4096);
    assert_int_equal(load_obj(gz, &s), KDRT_ERR_IO);
    assert_true(contains(kdrt_last_error(), "gzip"));
}

static void test_directory_as_input(void **state)
{
    (void)state;
    const char *dir = kdrt_test_tmpdir();
    kdrt_scene *s;
    /* OBJ: test_obj (test_error_directory) checks the exact message */
    assert_int_equal(load_obj(dir, &s), KDRT_ERR_IO);
    assert_true(contains(kdrt_last_error(), "Is a directory"));
    assert_int_equal(load_tree(dir), KDRT_ERR_IO);
    assert_true(contains(kdrt_last_error(), dir));
    char buf[256];
    assert_int_equal(kdrt_tree_file_info(dir, 0, buf, sizeof buf, NULL), KDRT_ERR_IO);
    /* An mtllib naming a directory is a missing library: a warning, default material. */
    const char *d2 = fresh_dir("mtl-is-dir");
    char o[800], m[800];
    snprintf(o, sizeof o, "%s/a.obj", d2);
    snprintf(m, sizeof m, "%s/lib.mtl", d2);
    assert_int_equal(mkdir(m, 0755), 0);
    write_text(o, "mtllib lib.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
    assert_int_equal(load_obj(o, &s), KDRT_OK);
    kdrt_scene_info info;
    assert_int_equal(kdrt_scene_get_info(s, &info), KDRT_OK);
    assert_int_equal(info.material_count, 0);
    assert_true(info.warning_count >= 1);
    kdrt_scene_release(s);
}

static void test_missing_file(void **state)
{
    (void)state;
    const char *p = tmp_path("no-such.kdtree");
    assert_int_equal(load_tree(p), KDRT_ERR_IO);
    assert_true(contains(kdrt_last_error(), p));
    assert_true(contains(kdrt_last_error(), "No such file or directory"));
    char buf[64];
    size_t needed = 1234;
    assert_int_equal(kdrt_tree_file_info(p, 0, buf, sizeof buf, &needed), KDRT_ERR_IO);
    kdrt_scene *s;
    assert_int_equal(load_obj(tmp_path("no-such.obj"), &s), KDRT_ERR_IO);
    assert_true(contains(kdrt_last_error(), "No such file or directory"));
}

static void test_unreadable(void **state)
{
    (void)state;
    kdrt_scene *s;
    /* /proc/self/mem opens but every read at offset 0 fails (EIO), for root too. */
    assert_int_equal(load_obj("/proc/self/mem", &s), KDRT_ERR_IO);
    assert_true(contains(kdrt_last_error(), "/proc/self/mem: "));
    kdrt_status st = load_tree("/proc/self/mem");
    assert_true(st == KDRT_ERR_IO || st == KDRT_ERR_FORMAT);
    assert_true(contains(kdrt_last_error(), "/proc/self/mem"));
    /* Permission bits: meaningful only when not running as root. */
    const char *p = tmp_path("mode000.obj");
    write_text(p, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
    assert_int_equal(chmod(p, 0), 0);
    if (geteuid() == 0) {
        fprintf(stderr, "SKIP (part): running as root, chmod 000 does not block reading\n");
    } else {
        assert_int_equal(load_obj(p, &s), KDRT_ERR_IO);
        assert_true(contains(kdrt_last_error(), "Permission denied"));
    }
    chmod(p, 0644);
}

static void test_unwritable(void **state)
{
    (void)state;
    kdrt_tree *t = small_tree();
    float rgb[4 * 4 * 3] = {0};
    /* A folder that does not exist (test_format covers it for kdrt_tree_save too) */
    assert_int_equal(kdrt_image_write(tmp_path("no/such/dir/a.png"), rgb, 4, 4, KDRT_IMAGE_AUTO),
                     KDRT_ERR_IO);
    assert_true(contains(kdrt_last_error(), "no/such/dir/a.png"));
    /* A file system that refuses new files, for root too */
    assert_int_equal(kdrt_tree_save(t, "/proc/self/x.kdtree"), KDRT_ERR_IO);
    assert_true(contains(kdrt_last_error(), "/proc/self/x.kdtree"));
    assert_int_equal(kdrt_image_write("/proc/self/x.ppm", rgb, 4, 4, KDRT_IMAGE_AUTO), KDRT_ERR_IO);
    /* The output path is a folder: the temporary file is removed again */
    const char *dir = fresh_dir("out-is-dir");
    char target[800], inner[900];
    snprintf(target, sizeof target, "%s/img.png", dir);
    assert_int_equal(mkdir(target, 0755), 0);
    snprintf(inner, sizeof inner, "%s/keep", target);
    write_text(inner, "x");
    assert_int_equal(kdrt_image_write(target, rgb, 4, 4, KDRT_IMAGE_AUTO), KDRT_ERR_IO);
    assert_int_equal(dir_entries(dir), 1);
    /* A read-only folder, when permissions apply to us */
    const char *ro = fresh_dir("read-only");
    assert_int_equal(chmod(ro, 0555), 0);
    char p[800];
    snprintf(p, sizeof p, "%s/t.kdtree", ro);
    if (geteuid() == 0) {
        fprintf(stderr, "SKIP (part): running as root, mode 0555 does not block writing\n");
    } else {
        assert_int_equal(kdrt_tree_save(t, p), KDRT_ERR_IO);
        assert_true(contains(kdrt_last_error(), "Permission denied"));
        assert_int_equal(dir_entries(ro), 0);
    }
    chmod(ro, 0755);
    kdrt_tree_release(t);
}

/* ------------------------------------------------------------------------------------------ */
/* Disk full while writing                                                                     */
/* ------------------------------------------------------------------------------------------ */

/* Run a save in a child process whose file size limit is `limit` bytes with SIGXFSZ ignored, so
 * that write() fails with EFBIG exactly as it fails with ENOSPC on a full disk (the kdbuild CLI
 * test simulates ENOSPC itself with an LD_PRELOAD shim). Returns the child's kdrt_status. */
static kdrt_status save_with_size_limit(const kdrt_tree *tree, const float *rgb, uint32_t w,
                                        uint32_t h, const char *path, rlim_t limit, char *msg,
                                        size_t msg_size)
{
    int fds[2];
    assert_int_equal(pipe(fds), 0);
    pid_t pid = fork();
    assert_true(pid >= 0);
    if (pid == 0) {
        close(fds[0]);
        signal(SIGXFSZ, SIG_IGN);
        struct rlimit rl = {limit, limit};
        if (setrlimit(RLIMIT_FSIZE, &rl) != 0) _exit(100);
        kdrt_status st = tree ? kdrt_tree_save(tree, path) : kdrt_image_write(path, rgb, w, h, KDRT_IMAGE_AUTO);
        const char *e = kdrt_last_error();
        ssize_t n = write(fds[1], e, strlen(e) + 1);
        (void)n;
        _exit(-st);
    }
    close(fds[1]);
    ssize_t n = read(fds[0], msg, msg_size - 1);
    msg[n > 0 ? n : 0] = '\0';
    close(fds[0]);
    int ws;
    assert_int_equal(waitpid(pid, &ws, 0), pid);
    assert_true(WIFEXITED(ws));
    assert_int_not_equal(WEXITSTATUS(ws), 100);
    return (kdrt_status)-WEXITSTATUS(ws);
}

static void test_disk_full(void **state)
{
    (void)state;
    char buf[1024];
    const char *obj = kdrt_test_scene_path("suzanne.obj", buf, sizeof buf);
    kdrt_tree *t;
    if (obj) {
        kdrt_scene *s;
        assert_int_equal(load_obj(obj, &s), KDRT_OK);
        t = NULL;
        assert_int_equal(kdrt_tree_build(s, NULL, &t), KDRT_OK);
        kdrt_scene_release(s);
    } else {
        t = small_tree();
    }
    const char *dir = fresh_dir("disk-full");
    char path[800], msg[1024];
    snprintf(path, sizeof path, "%s/tree.kdtree", dir);
    /* An old file at the target survives a failed save unchanged. */
    write_text(path, "old");
    kdrt_status st = save_with_size_limit(t, NULL, 0, 0, path, 1024, msg, sizeof msg);
    assert_int_equal(st, KDRT_ERR_IO);
    assert_true(contains(msg, "tree.kdtree"));
    assert_int_equal(dir_entries(dir), 1);
    struct stat sb;
    assert_int_equal(stat(path, &sb), 0);
    assert_int_equal(sb.st_size, 3);
    /* No target before: none after. */
    unlink(path);
    assert_int_equal(save_with_size_limit(t, NULL, 0, 0, path, 1024, msg, sizeof msg), KDRT_ERR_IO);
    assert_int_equal(dir_entries(dir), 0);
    /* Images, in every format */
    static float rgb[256 * 256 * 3];
    for (size_t i = 0; i < sizeof rgb / sizeof rgb[0]; i++) rgb[i] = (float)(i % 977) / 977.0f;
    const char *names[] = {"img.png", "img.ppm", "img.pfm"};
    for (int i = 0; i < 3; i++) {
        snprintf(path, sizeof path, "%s/%s", dir, names[i]);
        st = save_with_size_limit(NULL, rgb, 256, 256, path, 4096, msg, sizeof msg);
        assert_int_equal(st, KDRT_ERR_IO);
        assert_true(contains(msg, names[i]));
        assert_int_equal(dir_entries(dir), 0);
    }
    /* and with room enough, the same calls succeed */
    snprintf(path, sizeof path, "%s/tree.kdtree", dir);
    assert_int_equal(save_with_size_limit(t, NULL, 0, 0, path, RLIM_INFINITY, msg, sizeof msg), KDRT_OK);
    assert_int_equal(kdrt_tree_verify_file(path), KDRT_OK);
    kdrt_tree_release(t);
}

/* ------------------------------------------------------------------------------------------ */
/* 4 GB lines, streamed through a FIFO                                                         */
/* ------------------------------------------------------------------------------------------ */

typedef struct feeder {
    char path[800];
    const char *head, *tail;
    char fill;
    uint64_t fill_bytes;
    uint64_t written;
    long max_rss_kb;       /* largest VmRSS of this process seen while feeding */
} feeder;

static long rss_kb(void)
{
    FILE *f = fopen("/proc/self/statm", "r");
    if (!f) return -1;
    long pages = 0, resident = 0;
    if (fscanf(f, "%ld %ld", &pages, &resident) != 2) resident = -1;
    fclose(f);
    return resident < 0 ? -1 : resident * (sysconf(_SC_PAGESIZE) / 1024);
}

static void *feed(void *arg)
{
    feeder *fd_ = arg;
    int fd = open(fd_->path, O_WRONLY);
    if (fd < 0) return NULL;
#ifdef F_SETPIPE_SZ
    fcntl(fd, F_SETPIPE_SZ, 1 << 20);
#endif
    static char chunk[1 << 20];
    memset(chunk, fd_->fill, sizeof chunk);
    bool ok = write(fd, fd_->head, strlen(fd_->head)) >= 0;
    uint64_t left = fd_->fill_bytes;
    while (ok && left) {
        size_t n = left < sizeof chunk ? (size_t)left : sizeof chunk;
        ssize_t w = write(fd, chunk, n);
        if (w <= 0) { ok = false; break; } /* EPIPE: the reader stopped */
        left -= (uint64_t)w;
        fd_->written += (uint64_t)w;
        if ((fd_->written & ((256u << 20) - 1)) < (uint64_t)w) {
            long r = rss_kb();
            if (r > fd_->max_rss_kb) fd_->max_rss_kb = r;
        }
    }
    if (ok) ok = write(fd, fd_->tail, strlen(fd_->tail)) >= 0;
    close(fd);
    return NULL;
}

static kdrt_status load_fed(feeder *f, kdrt_scene **out)
{
    pthread_t th;
    assert_int_equal(pthread_create(&th, NULL, feed, f), 0);
    kdrt_status st = load_obj(f->path, out);
    assert_int_equal(pthread_join(th, NULL), 0);
    return st;
}

static void test_huge_lines_fifo(void **state)
{
    (void)state;
    const char *env = getenv("KDRT_TEST_HUGE_LINES");
    if (env && strcmp(env, "0") == 0) {
        fprintf(stderr, "SKIP: KDRT_TEST_HUGE_LINES=0\n");
        skip();
    }
    signal(SIGPIPE, SIG_IGN);
    const uint64_t four_gb = (uint64_t)4 << 30;
    feeder f;
    memset(&f, 0, sizeof f);
    snprintf(f.path, sizeof f.path, "%s", tmp_path("huge.fifo"));
    assert_int_equal(mkfifo(f.path, 0600), 0);
    long before = rss_kb();

    /* A 4 GB comment line between statements: skipped while streaming, never held. */
    f.head = "v 0 0 0\nv 1 0 0\n# ";
    f.fill = 'x';
    f.fill_bytes = four_gb;
    f.tail = "\nv 0 1 0\nf 1 2 3\n";
    kdrt_scene *s;
    assert_int_equal(load_fed(&f, &s), KDRT_OK);
    assert_true(f.written == four_gb);
    kdrt_scene_info info;
    assert_int_equal(kdrt_scene_get_info(s, &info), KDRT_OK);
    assert_int_equal(info.triangle_count, 1);
    kdrt_scene_release(s);
    print_message("4 GB comment: RSS %ld kB before, at most %ld kB while streaming\n", before, f.max_rss_kb);
    assert_true(f.max_rss_kb - before < 64 * 1024); /* a few 1 MiB buffers, not gigabytes */

    /* A 4 GB statement: refused at the line limit, having buffered no more than the limit. */
    memset(&f, 0, sizeof f);
    snprintf(f.path, sizeof f.path, "%s", tmp_path("huge.fifo"));
    f.head = "v 0 0 0\nv 1 2 3";
    f.fill = ' ';
    f.fill_bytes = four_gb;
    f.tail = "\n";
    assert_int_equal(load_fed(&f, &s), KDRT_ERR_LIMIT);
    char expect[128];
    snprintf(expect, sizeof expect, "huge.fifo:2: line longer than %zu bytes", KDRT__TEXT_MAX_LINE);
    assert_true(contains(kdrt_last_error(), expect));
    assert_true(f.written < four_gb); /* the reader stopped early */
    print_message("4 GB statement: stopped after %llu MiB, RSS at most %ld kB\n",
                  (unsigned long long)(f.written >> 20), f.max_rss_kb);
    /* The buffer grows by doubling to the limit; a realloc may hold old and new copies at once
     * (and AddressSanitizer keeps freed blocks in quarantine): at most about 3 limits, far below
     * the 4 GB that buffering the line whole would take. */
    assert_true(f.max_rss_kb - before < 3 * (long)(KDRT__TEXT_MAX_LINE / 1024) + 64 * 1024);
    unlink(f.path);
}

static void test_pipe_gzip_refused(void **state)
{
    (void)state;
    signal(SIGPIPE, SIG_IGN);
    feeder f;
    memset(&f, 0, sizeof f);
    snprintf(f.path, sizeof f.path, "%s", tmp_path("gz.fifo"));
    assert_int_equal(mkfifo(f.path, 0600), 0);
    f.head = "\x1f\x8b\x08\x00 rest";
    f.tail = "";
    kdrt_scene *s;
    assert_int_equal(load_fed(&f, &s), KDRT_ERR_IO);
    assert_true(contains(kdrt_last_error(), "gzip data from a pipe"));
    unlink(f.path);
}

/* ------------------------------------------------------------------------------------------ */
/* Materials                                                                                   */
/* ------------------------------------------------------------------------------------------ */

static void test_mtl_bad_numbers(void **state)
{
    (void)state;
    /* Number syntax is test_obj's test_mtl_bad_number; here: every kind of bad value gives a
     * parse error naming file, line and statement, never a NaN material. */
    static const struct { const char *text; const char *what; } cases[] = {
        {"newmtl a\nKd nan 0 0\n", "Kd"},
        {"newmtl a\nKd 1 inf 0\n", "Kd"},
        {"newmtl a\nNs 1e39\n", "Ns"},
        {"newmtl a\nNi -nan\n", "Ni"},
        {"newmtl a\nd 0x10\n", "d"},
        {"newmtl a\nillum 2.5\n", "illum"},
        {"newmtl a\nillum 99999999999999999999\n", "illum"},
        {"newmtl a\nKs 1 2\n", "Ks"},
        {"newmtl a\nTf 1,0,0\n", "Tf"},
    };
    const char *dir = fresh_dir("mtl-bad");
    char o[800], m[800];
    snprintf(o, sizeof o, "%s/a.obj", dir);
    snprintf(m, sizeof m, "%s/a.mtl", dir);
    write_text(o, "mtllib a.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl a\nf 1 2 3\n");
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        write_text(m, cases[i].text);
        kdrt_scene *s;
        kdrt_status st = load_obj(o, &s);
        if (st == KDRT_OK) {
            /* accepted (e.g. Ks with two numbers, if the reader allows it): must be finite */
            kdrt_material mat;
            assert_int_equal(kdrt_scene_get_material(s, 0, &mat), KDRT_OK);
            const float *f = mat.ambient;
            for (int k = 0; k < 19; k++) assert_true(isfinite(f[k]));
            kdrt_scene_release(s);
            print_message("accepted: %s", cases[i].text);
            continue;
        }
        assert_int_equal(st, KDRT_ERR_PARSE);
        assert_true(contains(kdrt_last_error(), "a.mtl:2:"));
        assert_true(contains(kdrt_last_error(), cases[i].what));
    }
}

/* ------------------------------------------------------------------------------------------ */
/* Absurd options                                                                              */
/* ------------------------------------------------------------------------------------------ */

static void test_absurd_build_options(void **state)
{
    (void)state;
    kdrt_scene *s = small_scene();
    kdrt_build_options o;
    kdrt_tree *t = (kdrt_tree *)1;
    kdrt_build_options_init(&o);
    o.threads = -1;
    assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_ERR_INVALID_ARGUMENT);
    assert_null(t);
    kdrt_build_options_init(&o);
    o.cost_intersect = NAN;
    assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_build_options_init(&o);
    o.cost_traversal = -1;
    assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_build_options_init(&o);
    o.empty_bonus = 1;
    assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_build_options_init(&o);
    o.max_depth = 1000;
    assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_ERR_INVALID_ARGUMENT);
    /* 0 threads means "all cores"; a huge count is capped, not an error or a thread bomb */
    kdrt_build_options_init(&o);
    o.threads = 0;
    assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_OK);
    kdrt_tree_release(t);
    kdrt_build_options_init(&o);
    o.threads = 100000;
    assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_OK);
    kdrt_tree_release(t);
    kdrt_scene_release(s);
}

static void test_absurd_render_options(void **state)
{
    (void)state;
    kdrt_tree *t = small_tree();
    kdrt_camera *c = small_camera(8, 8);
    float rgb[8 * 8 * 3];
    kdrt_render_options o;
    kdrt_render_options_init(&o);
    o.threads = -3;
    assert_int_equal(kdrt_render(t, c, &o, rgb, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_true(contains(kdrt_last_error(), "threads"));
    kdrt_render_options_init(&o);
    o.threads = 0; /* all cores */
    assert_int_equal(kdrt_render(t, c, &o, rgb, NULL), KDRT_OK);
    o.threads = 100000;
    assert_int_equal(kdrt_render(t, c, &o, rgb, NULL), KDRT_OK);
    kdrt_render_options_init(&o);
    o.background[1] = NAN;
    assert_int_equal(kdrt_render(t, c, &o, rgb, NULL), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_render_options_init(&o);
    o.tile_size = 0;
    assert_int_equal(kdrt_render(t, c, &o, rgb, NULL), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_render_options_init(&o);
    o.area_light_samples = 0xffffffffu;
    assert_int_equal(kdrt_render(t, c, &o, rgb, NULL), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_render_options_init(&o);
    o.aa_mode = 77;
    assert_int_equal(kdrt_render(t, c, &o, rgb, NULL), KDRT_ERR_INVALID_ARGUMENT);
    /* a tile outside the image, and one whose x0 + w wraps around 2^32 */
    assert_int_equal(kdrt_render_tile(t, c, NULL, 4, 4, 8, 8, rgb, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_render_tile(t, c, NULL, 1, 0, 0xffffffffu, 1, rgb, NULL), KDRT_ERR_INVALID_ARGUMENT);

    /* Image sizes: a million pixels wide is refused before anything is allocated. */
    kdrt_camera *big = NULL;
    const float eye[3] = {0.5f, 0.5f, 2}, at[3] = {0.5f, 0.5f, 0}, up[3] = {0, 1, 0};
    assert_int_equal(kdrt_camera_create(eye, at, up, 60, 1000000, 1000000, &big), KDRT_ERR_INVALID_ARGUMENT);
    assert_null(big);
    assert_true(contains(kdrt_last_error(), "1000000"));
    assert_int_equal(kdrt_camera_set_size(c, 1000000, 1), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_set_size(c, 0, 8), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_image_write(tmp_path("wide.png"), rgb, 1000000, 1, KDRT_IMAGE_AUTO),
                     KDRT_ERR_INVALID_ARGUMENT);
    /* and the camera is unchanged by the failed calls */
    uint32_t w = 0, h = 0;
    assert_int_equal(kdrt_camera_get_lens(c, NULL, &w, &h), KDRT_OK);
    assert_int_equal(w, 8);
    assert_int_equal(h, 8);

    /* NaN cameras */
    const float nan3[3] = {NAN, 0, 0};
    assert_int_equal(kdrt_camera_create(nan3, at, up, 60, 8, 8, &big), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_set_view(c, eye, nan3, up), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_set_fov(c, NAN), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_set_fov(c, 180), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_set_fov(c, -1), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_tilt(c, KDRT_DIRECTION_UP, NAN), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_tilt(c, (kdrt_direction)9, 1), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_zoom(c, 0), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_zoom(c, INFINITY), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_camera_orbit(c, nan3, KDRT_DIRECTION_LEFT, 10), KDRT_ERR_INVALID_ARGUMENT);
    const float lo[3] = {0, 0, 0}, hi[3] = {1, 1, INFINITY};
    assert_int_equal(kdrt_camera_fit(c, lo, hi), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_ray r;
    assert_int_equal(kdrt_camera_ray(c, NAN, 1, &r), KDRT_ERR_INVALID_ARGUMENT);
    /* the camera still renders the original view */
    assert_int_equal(kdrt_render(t, c, NULL, rgb, NULL), KDRT_OK);

    /* Rays with NaN or zero directions miss, they are not errors */
    kdrt_ray nr = {{0.5f, 0.5f, 1}, 0, {NAN, 0, -1}, INFINITY};
    kdrt_hit hit;
    assert_int_equal(kdrt_tree_intersect(t, &nr, &hit), KDRT_OK);
    assert_int_equal(hit.prim, KDRT_INVALID_ID);
    kdrt_ray zr = {{0.5f, 0.5f, 1}, 0, {0, 0, 0}, INFINITY};
    assert_int_equal(kdrt_tree_intersect(t, &zr, &hit), KDRT_OK);
    assert_int_equal(hit.prim, KDRT_INVALID_ID);
    int32_t occ = 7;
    assert_int_equal(kdrt_tree_occluded(t, &nr, &occ), KDRT_OK);
    assert_int_equal(occ, 0);
    /* batch: negative threads, count with NULL arrays */
    kdrt_ray_batch b = {1, NULL, NULL, NULL, NULL, 0, INFINITY};
    float tt;
    assert_int_equal(kdrt_tree_intersect_batch(t, &b, &tt, NULL, NULL, NULL, 1), KDRT_ERR_INVALID_ARGUMENT);
    b.org = nr.org;
    b.dir = nr.dir;
    assert_int_equal(kdrt_tree_intersect_batch(t, &b, &tt, NULL, NULL, NULL, -1), KDRT_ERR_INVALID_ARGUMENT);
    b.count = SIZE_MAX;
    assert_int_equal(kdrt_tree_intersect_batch(t, &b, &tt, NULL, NULL, NULL, 1), KDRT_ERR_INVALID_ARGUMENT);

    /* Job options */
    kdrt_job_options jo;
    kdrt_job *job = (kdrt_job *)1;
    kdrt_job_options_init(&jo);
    jo.grid_spacing = 3; /* not a power of two */
    assert_int_equal(kdrt_job_start(t, c, &jo, NULL, NULL, &job), KDRT_ERR_INVALID_ARGUMENT);
    assert_null(job);
    kdrt_job_options_init(&jo);
    jo.grid_spacing = 0;
    assert_int_equal(kdrt_job_start(t, c, &jo, NULL, NULL, &job), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_job_options_init(&jo);
    jo.pieces_per_thread = 0;
    assert_int_equal(kdrt_job_start(t, c, &jo, NULL, NULL, &job), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_job_options_init(&jo);
    jo.render.threads = -1;
    assert_int_equal(kdrt_job_start(t, c, &jo, NULL, NULL, &job), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_job_options_init(&jo);
    jo.interpolation = 5;
    assert_int_equal(kdrt_job_start(t, c, &jo, NULL, NULL, &job), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_camera_release(c);
    kdrt_tree_release(t);
}

static void test_absurd_scene_input(void **state)
{
    (void)state;
    kdrt_scene *s = NULL;
    assert_int_equal(kdrt_scene_create(&s), KDRT_OK);
    const float pos[] = {0, 0, 0, 1, 0, 0, 0, NAN, 0};
    const float inf[] = {0, 0, 0, 1, 0, 0, 0, INFINITY, 0};
    const uint32_t idx[] = {0, 1, 2}, far_idx[] = {0, 1, 3};
    assert_int_equal(kdrt_scene_add_mesh(s, pos, 3, idx, 1, NULL, NULL, KDRT_INVALID_ID, NULL),
                     KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_add_mesh(s, inf, 3, idx, 1, NULL, NULL, KDRT_INVALID_ID, NULL),
                     KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_add_mesh(s, inf, 3, far_idx, 1, NULL, NULL, KDRT_INVALID_ID, NULL),
                     KDRT_ERR_INVALID_ARGUMENT);
    /* a count that would overflow 3 * count floats */
    assert_int_not_equal(kdrt_scene_add_mesh(s, inf, 0xffffffffu, idx, 0xffffffffu, NULL, NULL,
                                             KDRT_INVALID_ID, NULL), KDRT_OK);
    assert_int_equal(kdrt_scene_add_mesh(s, inf, 3, idx, 1, NULL, NULL, 5, NULL), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_material m;
    kdrt_material_init(&m);
    m.shininess = NAN;
    assert_int_equal(kdrt_scene_add_material(s, &m, "x", NULL), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_light l;
    kdrt_light_init(&l);
    l.type = 42;
    assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_light_init(&l);
    l.position[2] = NAN;
    assert_int_equal(kdrt_scene_add_light(s, &l, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_int_equal(kdrt_scene_remove_light(s, 0), KDRT_ERR_INVALID_ARGUMENT);
    float v[9];
    assert_int_equal(kdrt_scene_get_triangle(s, UINT64_MAX, v, NULL), KDRT_ERR_INVALID_ARGUMENT);
    assert_null(kdrt_scene_material_name(s, 12345));
    kdrt_scene_info info;
    assert_int_equal(kdrt_scene_get_info(s, &info), KDRT_OK);
    assert_int_equal(info.triangle_count, 0); /* every failed call left the scene unchanged */
    assert_int_equal(info.vertex_count, 0);
    assert_int_equal(info.material_count, 0);
    assert_int_equal(info.light_count, 0);
    kdrt_scene_release(s);
    kdrt_load_options lo;
    kdrt_load_options_init(&lo);
    lo.flags = 0x80000000u;
    assert_int_equal(kdrt_scene_load(tmp_path("x.obj"), &lo, &s), KDRT_ERR_INVALID_ARGUMENT);
    char buf[8];
    assert_int_equal(kdrt_tree_file_info(tmp_path("x.kdtree"), 0x100, buf, sizeof buf, NULL),
                     KDRT_ERR_INVALID_ARGUMENT);
}

/* ------------------------------------------------------------------------------------------ */
/* NULL handles and NULL out-pointers to every public function                                 */
/* ------------------------------------------------------------------------------------------ */

#define MAX_CALLED 128
static const char *called[MAX_CALLED];
static int called_count;

static void note(const char *name)
{
    for (int i = 0; i < called_count; i++)
        if (strcmp(called[i], name) == 0) return;
    assert_true(called_count < MAX_CALLED);
    called[called_count++] = name;
}

/* A call that must fail with KDRT_ERR_INVALID_ARGUMENT and a message naming the function. */
#define INVALID(fn, ...)                                                             \
    do {                                                                             \
        note(#fn);                                                                   \
        kdrt_status st_ = fn(__VA_ARGS__);                                          \
        if (st_ != KDRT_ERR_INVALID_ARGUMENT)                                        \
            fail_msg("%s(%s) returned %s", #fn, #__VA_ARGS__, kdrt_status_name(st_)); \
        if (!kdrt_last_error()[0]) fail_msg("%s(%s): no message", #fn, #__VA_ARGS__); \
    } while (0)
/* A call documented as a no-op (or a plain answer) for NULL: it must simply return. */
#define NOOP(fn, ...)   \
    do {                \
        note(#fn);      \
        fn(__VA_ARGS__); \
    } while (0)

static int job_cb(void *user, const kdrt_job_progress *p)
{
    (void)user;
    (void)p;
    return 0;
}

static void test_null_everywhere(void **state)
{
    (void)state;
    kdrt_tree *tree = small_tree();
    kdrt_scene *scene = kdrt_tree_scene(tree);
    kdrt_scene *open_scene = small_scene();
    kdrt_camera *cam = small_camera(4, 4);
    const float v3[3] = {0, 0, 1}, o3[3] = {0, 0, 0}, up[3] = {0, 1, 0};
    float rgb[4 * 4 * 3], f9[9];
    kdrt_ray ray = {{0.5f, 0.5f, 1}, 0, {0, 0, -1}, INFINITY};
    kdrt_hit hit;
    int32_t occ;
    kdrt_ray_batch batch = {1, ray.org, ray.dir, NULL, NULL, 0, INFINITY};
    const char *saved = tmp_path("null.kdtree");
    assert_int_equal(kdrt_tree_save(tree, saved), KDRT_OK);

    /* version and status: no handles; answers for any value */
    assert_non_null(kdrt_version_string());
    note("kdrt_version_string");
    assert_int_equal(kdrt_version_number(), KDRT_VERSION_NUMBER);
    note("kdrt_version_number");
    assert_non_null(kdrt_status_name((kdrt_status)12345));
    note("kdrt_status_name");
    assert_non_null(kdrt_status_string((kdrt_status)-12345));
    note("kdrt_status_string");
    assert_non_null(kdrt_last_error());
    note("kdrt_last_error");
    /* init functions accept NULL */
    NOOP(kdrt_material_init, NULL);
    NOOP(kdrt_light_init, NULL);
    NOOP(kdrt_load_options_init, NULL);
    NOOP(kdrt_build_options_init, NULL);
    NOOP(kdrt_render_options_init, NULL);
    NOOP(kdrt_job_options_init, NULL);
    /* retain / release / destroy accept NULL */
    NOOP(kdrt_scene_retain, NULL);
    NOOP(kdrt_scene_release, NULL);
    NOOP(kdrt_tree_retain, NULL);
    NOOP(kdrt_tree_release, NULL);
    NOOP(kdrt_camera_retain, NULL);
    NOOP(kdrt_camera_release, NULL);
    NOOP(kdrt_job_cancel, NULL);
    NOOP(kdrt_job_destroy, NULL);
    assert_null(kdrt_tree_scene(NULL));
    note("kdrt_tree_scene");
    assert_null(kdrt_scene_material_name(NULL, 0));
    note("kdrt_scene_material_name");

    /* scene */
    kdrt_scene *sp = (kdrt_scene *)1;
    INVALID(kdrt_scene_load, NULL, NULL, &sp);
    assert_null(sp);
    INVALID(kdrt_scene_load, "x.obj", NULL, NULL);
    INVALID(kdrt_scene_create, NULL);
    kdrt_material mat;
    kdrt_material_init(&mat);
    kdrt_light light;
    kdrt_light_init(&light);
    const float pos[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    const uint32_t idx[3] = {0, 1, 2};
    INVALID(kdrt_scene_add_mesh, NULL, pos, 3, idx, 1, NULL, NULL, KDRT_INVALID_ID, NULL);
    INVALID(kdrt_scene_add_mesh, open_scene, NULL, 3, idx, 1, NULL, NULL, KDRT_INVALID_ID, NULL);
    INVALID(kdrt_scene_add_mesh, open_scene, pos, 3, NULL, 1, NULL, NULL, KDRT_INVALID_ID, NULL);
    INVALID(kdrt_scene_add_material, NULL, &mat, "m", NULL);
    INVALID(kdrt_scene_add_material, open_scene, NULL, "m", NULL);
    INVALID(kdrt_scene_add_light, NULL, &light, NULL);
    INVALID(kdrt_scene_add_light, open_scene, NULL, NULL);
    INVALID(kdrt_scene_remove_light, NULL, 0);
    INVALID(kdrt_scene_get_info, NULL, NULL);
    INVALID(kdrt_scene_get_info, scene, NULL);
    INVALID(kdrt_scene_get_material, NULL, 0, &mat);
    INVALID(kdrt_scene_get_material, scene, 0, NULL);
    INVALID(kdrt_scene_set_material, NULL, 0, &mat);
    INVALID(kdrt_scene_set_material, scene, 0, NULL);
    INVALID(kdrt_scene_set_default_material, NULL, &mat);
    INVALID(kdrt_scene_set_default_material, scene, NULL);
    INVALID(kdrt_scene_get_default_material, NULL, &mat);
    INVALID(kdrt_scene_get_default_material, scene, NULL);
    INVALID(kdrt_scene_get_light, NULL, 0, &light);
    INVALID(kdrt_scene_get_light, scene, 0, NULL);
    INVALID(kdrt_scene_get_triangle, NULL, 0, f9, NULL);
    INVALID(kdrt_scene_get_arrays, NULL, NULL, NULL);
    INVALID(kdrt_scene_hash, NULL, NULL);
    INVALID(kdrt_scene_hash, scene, NULL);
    /* documented optional out-pointers really are optional */
    assert_int_equal(kdrt_scene_get_triangle(scene, 0, NULL, NULL), KDRT_OK);
    const float *pp = NULL;
    assert_int_equal(kdrt_scene_get_arrays(scene, &pp, NULL), KDRT_OK);
    assert_non_null(pp);

    /* tree */
    kdrt_tree *tp = (kdrt_tree *)1;
    INVALID(kdrt_tree_build, NULL, NULL, &tp);
    assert_null(tp);
    INVALID(kdrt_tree_build, open_scene, NULL, NULL);
    INVALID(kdrt_tree_get_stats, NULL, NULL);
    INVALID(kdrt_tree_get_stats, tree, NULL);
    INVALID(kdrt_tree_intersect, NULL, &ray, &hit);
    INVALID(kdrt_tree_intersect, tree, NULL, &hit);
    INVALID(kdrt_tree_intersect, tree, &ray, NULL);
    INVALID(kdrt_tree_occluded, NULL, &ray, &occ);
    INVALID(kdrt_tree_occluded, tree, NULL, &occ);
    INVALID(kdrt_tree_occluded, tree, &ray, NULL);
    INVALID(kdrt_tree_intersect_batch, NULL, &batch, NULL, NULL, NULL, NULL, 1);
    INVALID(kdrt_tree_intersect_batch, tree, NULL, NULL, NULL, NULL, NULL, 1);
    assert_int_equal(kdrt_tree_intersect_batch(tree, &batch, NULL, NULL, NULL, NULL, 1), KDRT_OK);
    INVALID(kdrt_tree_occluded_batch, NULL, &batch, NULL, 1);
    INVALID(kdrt_tree_occluded_batch, tree, NULL, NULL, 1);
    INVALID(kdrt_tree_save, NULL, saved);
    INVALID(kdrt_tree_save, tree, NULL);
    INVALID(kdrt_tree_save, tree, "");
    tp = (kdrt_tree *)1;
    INVALID(kdrt_tree_load, NULL, &tp);
    assert_null(tp);
    INVALID(kdrt_tree_load, saved, NULL);
    INVALID(kdrt_tree_verify_file, NULL);
    INVALID(kdrt_tree_file_info, NULL, 0, NULL, 0, NULL);
    char small[4];
    INVALID(kdrt_tree_file_info, saved, 0, NULL, sizeof small, NULL);
    size_t needed = 0;
    assert_int_equal(kdrt_tree_file_info(saved, 0, NULL, 0, &needed), KDRT_OK);
    assert_true(needed > 1);
    INVALID(kdrt_tree_scene_hash, NULL, NULL);
    INVALID(kdrt_tree_scene_hash, tree, NULL);

    /* camera */
    kdrt_camera *cp = (kdrt_camera *)1;
    INVALID(kdrt_camera_create, NULL, o3, up, 60, 4, 4, &cp);
    assert_null(cp);
    INVALID(kdrt_camera_create, v3, NULL, up, 60, 4, 4, &cp);
    INVALID(kdrt_camera_create, v3, o3, NULL, 60, 4, 4, &cp);
    INVALID(kdrt_camera_create, v3, o3, up, 60, 4, 4, NULL);
    INVALID(kdrt_camera_set_view, NULL, v3, o3, up);
    INVALID(kdrt_camera_set_view, cam, NULL, o3, up);
    INVALID(kdrt_camera_set_fov, NULL, 60);
    INVALID(kdrt_camera_set_size, NULL, 4, 4);
    INVALID(kdrt_camera_get_view, NULL, NULL, NULL, NULL);
    assert_int_equal(kdrt_camera_get_view(cam, NULL, NULL, NULL), KDRT_OK);
    INVALID(kdrt_camera_get_lens, NULL, NULL, NULL, NULL);
    assert_int_equal(kdrt_camera_get_lens(cam, NULL, NULL, NULL), KDRT_OK);
    INVALID(kdrt_camera_tilt, NULL, KDRT_DIRECTION_UP, 1);
    INVALID(kdrt_camera_zoom, NULL, 2);
    INVALID(kdrt_camera_orbit, NULL, NULL, KDRT_DIRECTION_UP, 1);
    INVALID(kdrt_camera_fit, NULL, o3, v3);
    INVALID(kdrt_camera_fit, cam, NULL, v3);
    INVALID(kdrt_camera_fit, cam, o3, NULL);
    INVALID(kdrt_camera_fit_scene, NULL, scene);
    INVALID(kdrt_camera_fit_scene, cam, NULL);
    INVALID(kdrt_camera_ray, NULL, 1, 1, &ray);
    INVALID(kdrt_camera_ray, cam, 1, 1, NULL);

    /* rendering */
    INVALID(kdrt_render, NULL, cam, NULL, rgb, NULL);
    INVALID(kdrt_render, tree, NULL, NULL, rgb, NULL);
    INVALID(kdrt_render, tree, cam, NULL, NULL, NULL);
    INVALID(kdrt_render_tile, NULL, cam, NULL, 0, 0, 1, 1, rgb, NULL);
    INVALID(kdrt_render_tile, tree, NULL, NULL, 0, 0, 1, 1, rgb, NULL);
    INVALID(kdrt_render_tile, tree, cam, NULL, 0, 0, 1, 1, NULL, NULL);
    INVALID(kdrt_image_write, NULL, rgb, 4, 4, KDRT_IMAGE_PNG);
    INVALID(kdrt_image_write, tmp_path("n.png"), NULL, 4, 4, KDRT_IMAGE_PNG);

    /* jobs */
    kdrt_job *jp = (kdrt_job *)1;
    INVALID(kdrt_job_start, NULL, cam, NULL, job_cb, NULL, &jp);
    assert_null(jp);
    INVALID(kdrt_job_start, tree, NULL, NULL, job_cb, NULL, &jp);
    INVALID(kdrt_job_start, tree, cam, NULL, job_cb, NULL, NULL);
    INVALID(kdrt_job_restart, NULL, cam, NULL);
    INVALID(kdrt_job_wait, NULL);
    INVALID(kdrt_job_copy_image, NULL, rgb, NULL, NULL);
    INVALID(kdrt_job_get_stats, NULL, NULL);
    kdrt_job *job = NULL;
    assert_int_equal(kdrt_job_start(tree, cam, NULL, NULL, NULL, &job), KDRT_OK);
    assert_int_equal(kdrt_job_wait(job), KDRT_OK);
    INVALID(kdrt_job_get_stats, job, NULL);
    INVALID(kdrt_job_copy_image, job, NULL, NULL, NULL);
    uint32_t w = 0, h = 0;
    assert_int_equal(kdrt_job_copy_image(job, rgb, &w, NULL), KDRT_OK);
    assert_int_equal(w, 4);
    /* rgb_out NULL: the size only */
    w = 0;
    assert_int_equal(kdrt_job_copy_image(job, NULL, &w, &h), KDRT_OK);
    assert_int_equal(w, 4);
    assert_true(h > 0);
    /* invalid options on restart: rejected, and the job keeps its finished frame and image */
    kdrt_job_options bad;
    kdrt_job_options_init(&bad);
    bad.grid_spacing = 3;
    INVALID(kdrt_job_restart, job, cam, &bad);
    assert_int_equal(kdrt_job_wait(job), KDRT_OK);
    assert_int_equal(kdrt_job_copy_image(job, rgb, NULL, NULL), KDRT_OK);
    /* restart with NULL camera and options keeps the previous ones */
    assert_int_equal(kdrt_job_restart(job, NULL, NULL), KDRT_OK);
    assert_int_equal(kdrt_job_wait(job), KDRT_OK);
    kdrt_job_destroy(job);

    kdrt_camera_release(cam);
    kdrt_scene_release(open_scene);
    kdrt_tree_release(tree);
}

/* Every KDRT_API function of include/kdrt.h must appear in test_null_everywhere (which runs
 * first). The header is read with comments and preprocessor lines removed, as
 * tests/unit/check_exports.sh reads it with the preprocessor. */
static void test_null_list_is_complete(void **state)
{
    (void)state;
    char path[1024];
    kdrt_test_source_path("include/kdrt.h", path, sizeof path);
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    static char text[1 << 18], code[1 << 18];
    size_t n = fread(text, 1, sizeof text - 1, f);
    fclose(f);
    assert_true(n > 0 && n < sizeof text - 1);
    text[n] = '\0';
    /* strip comments, then preprocessor lines */
    size_t m = 0;
    bool line_start = true;
    for (size_t i = 0; i < n;) {
        if (text[i] == '/' && text[i + 1] == '*') {
            char *e = strstr(text + i + 2, "*/");
            assert_non_null(e);
            i = (size_t)(e - text) + 2;
            code[m++] = ' ';
        } else if (text[i] == '/' && text[i + 1] == '/') {
            while (i < n && text[i] != '\n') i++;
        } else if (line_start && text[i] == '#') {
            /* a directive, with its continuation lines */
            while (i < n && !(text[i] == '\n' && text[i - 1] != '\\')) i++;
        } else {
            line_start = text[i] == '\n' || (line_start && isspace((unsigned char)text[i]));
            code[m++] = text[i++];
        }
    }
    code[m] = '\0';
    int declared = 0, missing = 0;
    for (char *p = strstr(code, "KDRT_API"); p; p = strstr(p + 8, "KDRT_API")) {
        char *paren = strchr(p, '(');
        assert_non_null(paren);
        char *e = paren;
        while (e > p && isspace((unsigned char)e[-1])) e--;
        char *b = e;
        while (b > p && (isalnum((unsigned char)b[-1]) || b[-1] == '_')) b--;
        char name[128];
        assert_true((size_t)(e - b) < sizeof name);
        memcpy(name, b, (size_t)(e - b));
        name[e - b] = '\0';
        declared++;
        bool found = false;
        for (int i = 0; i < called_count && !found; i++) found = strcmp(called[i], name) == 0;
        if (!found) {
            print_error("public function %s is not called with NULL arguments\n", name);
            missing++;
        }
    }
    print_message("%d KDRT_API functions declared, %d called with NULLs\n", declared, called_count);
    assert_true(declared >= 60);
    assert_int_equal(missing, 0);
    assert_int_equal(declared, called_count);
}

/* ------------------------------------------------------------------------------------------ */
/* Fuzz regressions                                                                            */
/* ------------------------------------------------------------------------------------------ */

/* Each input a fuzzer once crashed on (tests/fuzz/regressions) is read again: it must give its
 * documented answer (most are errors; the file name says what broke), never a crash. */
static void test_fuzz_regressions(void **state)
{
    (void)state;
    char dir[1024];
    kdrt_test_source_path("tests/fuzz/regressions", dir, sizeof dir);
    DIR *d = opendir(dir);
    assert_non_null(d);
    int count = 0;
    for (struct dirent *e; (e = readdir(d));) {
        const char *name = e->d_name;
        size_t len = strlen(name);
        char p[1400];
        snprintf(p, sizeof p, "%s/%s", dir, name);
        if (len > 7 && strcmp(name + len - 7, ".kdtree") == 0) {
            kdrt_status st = load_tree(p);
            print_message("%s: %s %s\n", name, kdrt_status_name(st), st ? kdrt_last_error() : "");
            if (strncmp(name, "walk-error", 10) == 0) assert_int_equal(st, KDRT_ERR_FORMAT);
            else assert_true(st == KDRT_OK || st == KDRT_ERR_FORMAT || st == KDRT_ERR_CHECKSUM);
            count++;
        } else if (strstr(name, ".obj")) {
            kdrt_scene *s;
            kdrt_status st = load_obj(p, &s);
            print_message("%s: %s %s\n", name, kdrt_status_name(st), st ? kdrt_last_error() : "");
            if (st == KDRT_OK) {
                /* these were found through the builder: the scene must index cleanly */
                kdrt_tree *t = NULL;
                kdrt_build_options o;
                kdrt_build_options_init(&o);
                o.threads = 1;
                assert_int_equal(kdrt_tree_build(s, &o, &t), KDRT_OK);
                kdrt_tree_release(t);
                kdrt_scene_release(s);
            } else {
                assert_true(st == KDRT_ERR_PARSE || st == KDRT_ERR_LIMIT || st == KDRT_ERR_IO);
            }
            count++;
        }
    }
    closedir(d);
    assert_true(count >= 3);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_empty_files),
        cmocka_unit_test(test_binary_garbage),
        cmocka_unit_test(test_directory_as_input),
        cmocka_unit_test(test_missing_file),
        cmocka_unit_test(test_unreadable),
        cmocka_unit_test(test_unwritable),
        cmocka_unit_test(test_disk_full),
        cmocka_unit_test(test_huge_lines_fifo),
        cmocka_unit_test(test_pipe_gzip_refused),
        cmocka_unit_test(test_mtl_bad_numbers),
        cmocka_unit_test(test_absurd_build_options),
        cmocka_unit_test(test_absurd_render_options),
        cmocka_unit_test(test_absurd_scene_input),
        cmocka_unit_test(test_null_everywhere),
        cmocka_unit_test(test_null_list_is_complete),
        cmocka_unit_test(test_fuzz_regressions),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
