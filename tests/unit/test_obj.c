/* test_obj.c - the Wavefront OBJ/MTL reader: features, triangulation, error classes, numbers,
 * and the shared test scenes' counts. */
#ifndef _GNU_SOURCE
#define _GNU_SOURCE
#endif
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <zlib.h>

#include "io/obj.h"
#include "io/text.h"
#include "kdrt.h"
#include "scene/scene.h"
#include "testutil.h"

/* ---------------------------------------------------------------------------------------- */
/* Helpers                                                                                   */
/* ---------------------------------------------------------------------------------------- */

static char path_buf[8][1024];
static int path_next;

/* Path of name inside the test's temporary directory (creating sub-directories as needed). */
static const char *tmp_path(const char *name)
{
    char *p = path_buf[path_next++ % 8];
    snprintf(p, 1024, "%s/%s", kdrt_test_tmpdir(), name);
    for (char *s = p + strlen(kdrt_test_tmpdir()) + 1; *s; s++) {
        if (*s != '/') continue;
        *s = '\0';
        mkdir(p, 0700);
        *s = '/';
    }
    return p;
}

static const char *write_file(const char *name, const char *content)
{
    const char *p = tmp_path(name);
    FILE *f = fopen(p, "wb");
    assert_non_null(f);
    fwrite(content, 1, strlen(content), f);
    fclose(f);
    return p;
}

typedef struct warnings {
    int count;
    char all[8192]; /* messages joined by '\n' */
} warnings;

static void on_warning(void *user, const char *message)
{
    warnings *w = user;
    w->count++;
    size_t len = strlen(w->all);
    snprintf(w->all + len, sizeof w->all - len, "%s\n", message);
}

static kdrt_status load_with(const char *path, uint32_t flags, warnings *w, kdrt_scene **out)
{
    kdrt_load_options o;
    kdrt_load_options_init(&o);
    o.flags = flags;
    if (w) {
        memset(w, 0, sizeof *w);
        o.warning = on_warning;
        o.warning_user = w;
    }
    return kdrt_scene_load(path, &o, out);
}

/* Load OBJ text written to name; assert success. */
static kdrt_scene *load_text(const char *name, const char *text, warnings *w)
{
    kdrt_scene *s = NULL;
    kdrt_status st = load_with(write_file(name, text), 0, w, &s);
    if (st != KDRT_OK) fprintf(stderr, "load failed: %s\n", kdrt_last_error());
    assert_int_equal(st, KDRT_OK);
    assert_non_null(s);
    return s;
}

/* Load OBJ text and assert it fails with status, and that the message names "name:line:". */
static void expect_error(const char *name, const char *text, kdrt_status status, int line,
                         const char *detail)
{
    kdrt_scene *s = (kdrt_scene *)1;
    kdrt_status st = load_with(write_file(name, text), 0, NULL, &s);
    if (st != status) fprintf(stderr, "expected %s, got %s: %s\n", kdrt_status_name(status),
                              kdrt_status_name(st), kdrt_last_error());
    assert_int_equal(st, status);
    assert_null(s);
    char where[256];
    snprintf(where, sizeof where, "%s:%d: ", name, line);
    if (!strstr(kdrt_last_error(), where)) fprintf(stderr, "message: %s\n", kdrt_last_error());
    assert_non_null(strstr(kdrt_last_error(), where));
    if (detail) {
        if (!strstr(kdrt_last_error(), detail)) fprintf(stderr, "message: %s\n", kdrt_last_error());
        assert_non_null(strstr(kdrt_last_error(), detail));
    }
}

static kdrt_scene_info info_of(const kdrt_scene *s)
{
    kdrt_scene_info info;
    assert_int_equal(kdrt_scene_get_info(s, &info), KDRT_OK);
    return info;
}

static double tri_area(const float v[9], double n_out[3])
{
    double e1[3], e2[3], c[3];
    for (int k = 0; k < 3; k++) {
        e1[k] = (double)v[3 + k] - v[k];
        e2[k] = (double)v[6 + k] - v[k];
    }
    c[0] = e1[1] * e2[2] - e1[2] * e2[1];
    c[1] = e1[2] * e2[0] - e1[0] * e2[2];
    c[2] = e1[0] * e2[1] - e1[1] * e2[0];
    if (n_out) memcpy(n_out, c, sizeof c);
    return 0.5 * sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
}

/* ---------------------------------------------------------------------------------------- */
/* Basic statements                                                                          */
/* ---------------------------------------------------------------------------------------- */

static void test_triangle(void **state)
{
    (void)state;
    kdrt_scene *s = load_text("tri.obj", "v 0 0 0\nv 1 0 0\nv 0 2 0\nf 1 2 3\n", NULL);
    kdrt_scene_info info = info_of(s);
    assert_int_equal(info.triangle_count, 1);
    assert_int_equal(info.vertex_count, 3);
    assert_int_equal(info.normal_count, 0);
    assert_int_equal(info.texcoord_count, 0);
    assert_int_equal(info.material_count, 0);
    assert_int_equal(info.warning_count, 0);
    float v[9];
    uint32_t m = 0;
    assert_int_equal(kdrt_scene_get_triangle(s, 0, v, &m), KDRT_OK);
    const float expect[9] = {0, 0, 0, 1, 0, 0, 0, 2, 0};
    for (int i = 0; i < 9; i++) assert_true(v[i] == expect[i]);
    assert_int_equal(m, KDRT_INVALID_ID);
    assert_true(info.bounds_max[1] == 2.0f && info.bounds_min[0] == 0.0f);
    kdrt_scene_release(s);
}

static void test_empty_file_is_empty_scene(void **state)
{
    (void)state;
    /* Decision: an OBJ with no statements is a valid scene with nothing in it. */
    kdrt_scene *s = load_text("empty.obj", "", NULL);
    kdrt_scene_info info = info_of(s);
    assert_int_equal(info.triangle_count, 0);
    assert_int_equal(info.vertex_count, 0);
    assert_true(info.bounds_min[0] > info.bounds_max[0]);
    kdrt_scene_release(s);
    s = load_text("comments.obj", "# only a comment\n\n   \n\t\n", NULL);
    assert_int_equal(info_of(s).triangle_count, 0);
    kdrt_scene_release(s);
}

static void test_vertex_extra_numbers(void **state)
{
    (void)state;
    /* x y z [w] or x y z r g b (and w r g b): 3..7 numbers, only xyz kept. */
    kdrt_scene *s = load_text("vx.obj", "v 1 2 3 1.0\nv 4 5 6 0.1 0.2 0.3\nv 7 8 9 1 0.1 0.2 0.3\nf 1 2 3\n", NULL);
    assert_int_equal(info_of(s).vertex_count, 3);
    assert_true(s->positions[3] == 4.0f && s->positions[8] == 9.0f);
    kdrt_scene_release(s);
    expect_error("v8.obj", "v 1 2 3 4 5 6 7 8\n", KDRT_ERR_PARSE, 1, "at most 7");
    expect_error("v2.obj", "\nv 1 2\n", KDRT_ERR_PARSE, 2, "at least 3");
}

static void test_texcoords(void **state)
{
    (void)state;
    kdrt_scene *s = load_text("vt.obj",
                              "v 0 0 0\nv 1 0 0\nv 0 1 0\n"
                              "vt 0.25\nvt 0.5 0.75\nvt 0.1 0.2 0.3\n"
                              "f 1/1 2/2 3/3\n",
                              NULL);
    kdrt_scene_info info = info_of(s);
    assert_int_equal(info.texcoord_count, 3);
    assert_int_equal(info.normal_count, 0);
    assert_non_null(s->tri_texcoord);
    assert_null(s->tri_normal);
    assert_true(s->texcoords[0] == 0.25f && s->texcoords[1] == 0.0f);
    assert_true(s->texcoords[2] == 0.5f && s->texcoords[3] == 0.75f);
    assert_true(s->texcoords[4] == 0.1f && s->texcoords[5] == 0.2f);
    assert_int_equal(s->tri_texcoord[0], 0);
    assert_int_equal(s->tri_texcoord[2], 2);
    kdrt_scene_release(s);
    expect_error("vt4.obj", "vt 1 2 3 4\n", KDRT_ERR_PARSE, 1, "at most 3");
    expect_error("vt0.obj", "vt\n", KDRT_ERR_PARSE, 1, NULL);
}

static void test_face_forms(void **state)
{
    (void)state;
    const char *head = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvn 0 0 1\nvn 0 0 1\nvn 0 0 1\n";
    const char *faces[4] = {"f 1 2 3\n", "f 1/1 2/2 3/3\n", "f 1//1 2//2 3//3\n", "f 1/1/1 2/2/2 3/3/3\n"};
    for (int form = 0; form < 4; form++) {
        char text[512];
        snprintf(text, sizeof text, "%s%s", head, faces[form]);
        kdrt_scene *s = load_text("forms.obj", text, NULL);
        kdrt_scene_info info = info_of(s);
        assert_int_equal(info.triangle_count, 1);
        bool vt = form == 1 || form == 3, vn = form == 2 || form == 3;
        /* only what faces reference is kept */
        assert_int_equal(info.texcoord_count, vt ? 3 : 0);
        assert_int_equal(info.normal_count, vn ? 3 : 0);
        assert_int_equal(s->tri_texcoord != NULL, vt);
        assert_int_equal(s->tri_normal != NULL, vn);
        if (vn) assert_int_equal(s->tri_normal[1], 1);
        kdrt_scene_release(s);
    }
}

static void test_faces_with_and_without_normals(void **state)
{
    (void)state;
    /* Across faces, forms may differ (CornellBox-Water does this); missing ones are INVALID. */
    kdrt_scene *s = load_text("mixfaces.obj",
                              "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvt 0.5 0.5\n"
                              "f 1 2 3\nf 1//1 2//1 3//1\nf 1/1/1 2/1/1 3/1/1\n",
                              NULL);
    assert_int_equal(info_of(s).triangle_count, 3);
    assert_non_null(s->tri_normal);
    assert_non_null(s->tri_texcoord);
    assert_int_equal(s->tri_normal[0], KDRT_INVALID_ID);
    assert_int_equal(s->tri_normal[3], 0);
    assert_int_equal(s->tri_texcoord[3], KDRT_INVALID_ID);
    assert_int_equal(s->tri_texcoord[6], 0);
    kdrt_scene_release(s);
}

static void test_negative_indices(void **state)
{
    (void)state;
    kdrt_scene *s = load_text("neg.obj",
                              "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf -3//-1 -2//-1 -1//-1\n"
                              "v 5 5 5\nf -4 -3 -1\n",
                              NULL);
    assert_int_equal(info_of(s).triangle_count, 2);
    assert_int_equal(s->tri_vertex[0], 0);
    assert_int_equal(s->tri_vertex[2], 2);
    assert_int_equal(s->tri_normal[0], 0);
    assert_int_equal(s->tri_vertex[3], 0);
    assert_int_equal(s->tri_vertex[4], 1);
    assert_int_equal(s->tri_vertex[5], 3);
    kdrt_scene_release(s);
    expect_error("negbad.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n", KDRT_ERR_PARSE, 4,
                 "face index -4 out of range (3 vertices)");
}

static void test_unreferenced_normals_dropped(void **state)
{
    (void)state;
    /* Scene memory follows what faces use: vn/vt nobody references are not kept. */
    kdrt_scene *s = load_text("unref.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvt 0 0\nf 1 2 3\n", NULL);
    kdrt_scene_info info = info_of(s);
    assert_int_equal(info.normal_count, 0);
    assert_int_equal(info.texcoord_count, 0);
    assert_null(s->normals);
    assert_null(s->texcoords);
    kdrt_scene_release(s);
}

static void test_groups(void **state)
{
    (void)state;
    kdrt_scene *s = load_text("groups.obj",
                              "g\no cube thing\ng a b\ns 1\ns off\nv 0 0 0\nv 1 0 0\nv 0 1 0\ng c\nf 1 2 3\n", NULL);
    kdrt_scene_info info = info_of(s);
    assert_int_equal(info.group_count, 4); /* "cube thing", a, b, c; the empty g is not a name */
    assert_int_equal(info.warning_count, 0);
    kdrt_scene_release(s);
}

static void test_skipped_and_unknown_keywords(void **state)
{
    (void)state;
    warnings w;
    kdrt_scene *s = load_text("skip.obj",
                              "v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\nl 2 3\np 1\ncstype bspline\n"
                              "frobnicate 1 2\nfrobnicate 3\nf 1 2 3\n",
                              &w);
    assert_int_equal(info_of(s).triangle_count, 1);
    /* one warning per keyword: l, p, cstype, frobnicate */
    assert_int_equal(w.count, 4);
    assert_int_equal(info_of(s).warning_count, 4);
    assert_non_null(strstr(w.all, "skip.obj:4: 'l'"));
    assert_non_null(strstr(w.all, "skip.obj:6: 'p'"));
    assert_non_null(strstr(w.all, "skip.obj:8: unknown statement 'frobnicate'"));
    kdrt_scene_release(s);
}

/* ---------------------------------------------------------------------------------------- */
/* Text handling                                                                             */
/* ---------------------------------------------------------------------------------------- */

static void test_crlf_tabs_bom_trailing_space(void **state)
{
    (void)state;
    kdrt_scene *s = load_text("crlf.obj",
                              "\xEF\xBB\xBFv\t0 0 0 \r\n"
                              "v  1\t0  0\t\r\n"
                              "\r\n"
                              "  v 0 1 0   \r\n"
                              "f\t1\t2\t3\t\r\n"
                              "f 1 2 3 # trailing comment\r\n",
                              NULL);
    assert_int_equal(info_of(s).triangle_count, 2);
    assert_int_equal(info_of(s).vertex_count, 3);
    kdrt_scene_release(s);
    /* a line number after CRLF lines is still right */
    expect_error("crlf2.obj", "v 0 0 0\r\nv 1 0 0\r\nv 0 1 x\r\n", KDRT_ERR_PARSE, 3, "bad number 'x'");
}

static void test_line_continuation_joins(void **state)
{
    (void)state;
    kdrt_scene *s = load_text("cont2.obj",
                              "v 0 0 0\nv 1 0 \\\n 0\nv 1 1 \\\r\n0\nv 0 1 0\n"
                              "f 1 2 \\\n 3 \\\n 4\n"
                              "# a comment ending in a backslash does not continue \\\n"
                              "f 1 2 3\n",
                              NULL);
    kdrt_scene_info info = info_of(s);
    assert_int_equal(info.vertex_count, 4);
    assert_int_equal(info.triangle_count, 3);
    assert_true(s->positions[3] == 1.0f && s->positions[5] == 0.0f);
    kdrt_scene_release(s);
    /* errors name the first physical line of the joined line; later lines stay counted */
    expect_error("cont3.obj", "v 0 0 0\nv 1 \\\n0 \\\n0\nv 0 q 0\n", KDRT_ERR_PARSE, 5, "bad number 'q'");
    expect_error("cont4.obj", "v 0 0 0\nv 1 \\\n0 \\\nq\n", KDRT_ERR_PARSE, 2, "bad number 'q'");
}

static void test_long_comment_streamed(void **state)
{
    (void)state;
    /* A comment line much longer than the buffer limit is skipped, never held. */
    const char *p = tmp_path("longcomment.obj");
    FILE *f = fopen(p, "wb");
    assert_non_null(f);
    fputs("v 0 0 0\nv 1 0 0\n#", f);
    char chunk[4096];
    memset(chunk, 'c', sizeof chunk);
    for (int i = 0; i < 1024; i++) fwrite(chunk, 1, sizeof chunk, f); /* 4 MiB */
    fputs("\nv 0 1 0\nf 1 2 3\n", f);
    fclose(f);
    kdrt_scene *s = NULL;
    kdrt_load_options o;
    kdrt_load_options_init(&o);
    assert_int_equal(kdrt__obj_load_limited(p, &o, 1000, &s), KDRT_OK);
    assert_int_equal(info_of(s).triangle_count, 1);
    kdrt_scene_release(s);
}

static void test_long_face_line(void **state)
{
    (void)state;
    /* One face with 1,000,000 corners (a convex circle): about 7 MB on one line. It must be
     * read whole and fanned in linear time. */
    const int n = 1000000;
    const char *p = tmp_path("bigface.obj");
    FILE *f = fopen(p, "wb");
    assert_non_null(f);
    for (int i = 0; i < n; i++) {
        double a = 2 * M_PI * i / n;
        fprintf(f, "v %.7f %.7f 0\n", cos(a), sin(a));
    }
    fputs("f", f);
    for (int i = 1; i <= n; i++) fprintf(f, " %d", i);
    fputs("\n", f);
    fclose(f);
    kdrt_scene *s = NULL;
    assert_int_equal(load_with(p, 0, NULL, &s), KDRT_OK);
    assert_int_equal(info_of(s).triangle_count, n - 2);
    kdrt_scene_release(s);
    remove(p);
}

static void test_gzip_by_magic(void **state)
{
    (void)state;
    /* Named without .gz: detected by its magic bytes. */
    const char *p = tmp_path("packed.dat");
    gzFile gz = gzopen(p, "wb");
    assert_non_null(gz);
    gzputs(gz, "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n");
    for (int i = 0; i < 20000; i++) gzputs(gz, "f 1 2 3\nf 2 4 3\n");
    gzclose(gz);
    kdrt_scene *s = NULL;
    assert_int_equal(load_with(p, 0, NULL, &s), KDRT_OK);
    assert_int_equal(info_of(s).triangle_count, 40000);
    kdrt_scene_release(s);

    /* A truncated gzip stream is an I/O error, not a silently shorter scene. */
    FILE *f = fopen(p, "rb");
    assert_non_null(f);
    unsigned char buf[1 << 16];
    size_t len = fread(buf, 1, sizeof buf, f);
    fclose(f);
    assert_true(len > 40);
    const char *q = tmp_path("truncated.obj.gz");
    f = fopen(q, "wb");
    fwrite(buf, 1, len / 2, f);
    fclose(f);
    s = (kdrt_scene *)1;
    assert_int_equal(load_with(q, 0, NULL, &s), KDRT_ERR_IO);
    assert_null(s);
    assert_non_null(strstr(kdrt_last_error(), "truncated.obj.gz"));
}

/* ---------------------------------------------------------------------------------------- */
/* Triangulation                                                                             */
/* ---------------------------------------------------------------------------------------- */

static bool point_in_polygon(const double (*poly)[2], int n, double x, double y)
{
    bool in = false;
    for (int i = 0, j = n - 1; i < n; j = i++) {
        if ((poly[i][1] > y) != (poly[j][1] > y) &&
            x < (poly[j][0] - poly[i][0]) * (y - poly[i][1]) / (poly[j][1] - poly[i][1]) + poly[i][0])
            in = !in;
    }
    return in;
}

static double polygon_area(const double (*poly)[2], int n)
{
    double a = 0;
    for (int i = 0, j = n - 1; i < n; j = i++) a += poly[j][0] * poly[i][1] - poly[i][0] * poly[j][1];
    return 0.5 * fabs(a);
}

/* Write the 2D polygon lifted into the tilted plane z = 0.5x + 0.25y (so no coordinate plane
 * is the polygon's), triangulate it, and check: n-2 triangles, total area = polygon area, every
 * triangle's centroid inside the polygon, every triangle facing the polygon's way. */
static void check_polygon(const char *name, const double (*poly)[2], int n)
{
    char text[8192];
    size_t len = 0;
    for (int i = 0; i < n; i++)
        len += (size_t)snprintf(text + len, sizeof text - len, "v %.9g %.9g %.9g\n", poly[i][0], poly[i][1],
                                0.5 * poly[i][0] + 0.25 * poly[i][1]);
    len += (size_t)snprintf(text + len, sizeof text - len, "f");
    for (int i = 1; i <= n; i++) len += (size_t)snprintf(text + len, sizeof text - len, " %d", i);
    snprintf(text + len, sizeof text - len, "\n");
    kdrt_scene *s = load_text(name, text, NULL);
    kdrt_scene_info info = info_of(s);
    assert_int_equal(info.triangle_count, (uint64_t)(n - 2));
    double signed2d = 0;
    for (int i = 0, j = n - 1; i < n; j = i++) signed2d += poly[j][0] * poly[i][1] - poly[i][0] * poly[j][1];
    double total = 0;
    const double tilt = sqrt(1 + 0.25 + 0.0625); /* area scale of the tilted plane */
    for (uint64_t t = 0; t < info.triangle_count; t++) {
        float v[9];
        double nrm[3];
        assert_int_equal(kdrt_scene_get_triangle(s, t, v, NULL), KDRT_OK);
        double a = tri_area(v, nrm);
        total += a;
        if (a > 1e-9) {
            /* same orientation as the polygon: sign of the z component of the normal */
            assert_true((nrm[2] > 0) == (signed2d > 0));
            double cx = (v[0] + v[3] + v[6]) / 3.0, cy = (v[1] + v[4] + v[7]) / 3.0;
            assert_true(point_in_polygon(poly, n, cx, cy));
        }
    }
    assert_true(fabs(total - polygon_area(poly, n) * tilt) < 1e-4 * (1 + total));
    kdrt_scene_release(s);
}

static void test_concave_l_hexagon(void **state)
{
    (void)state;
    /* Starts at (2,1), next to the reflex corner (1,1): a fan from it would cover the missing
     * square. Area 3. */
    const double l[6][2] = {{2, 1}, {1, 1}, {1, 2}, {0, 2}, {0, 0}, {2, 0}};
    check_polygon("l.obj", l, 6);
    /* the same clockwise */
    double r[6][2];
    for (int i = 0; i < 6; i++) {
        r[i][0] = l[5 - i][0];
        r[i][1] = l[5 - i][1];
    }
    check_polygon("l_cw.obj", (const double(*)[2])r, 6);
    /* every rotation of the corner order */
    for (int k = 1; k < 6; k++) {
        double q[6][2];
        for (int i = 0; i < 6; i++) {
            q[i][0] = l[(i + k) % 6][0];
            q[i][1] = l[(i + k) % 6][1];
        }
        check_polygon("l_rot.obj", (const double(*)[2])q, 6);
    }
}

static void test_concave_quad_and_comb(void **state)
{
    (void)state;
    /* A dart (concave quad) starting at its reflex corner. */
    const double dart[4][2] = {{1, 0.5}, {0, 0}, {1, 3}, {2, 0}};
    check_polygon("dart.obj", dart, 4);
    /* A comb with 8 teeth: 32 corners, 16 of them reflex. */
    double comb[40][2];
    int n = 0;
    comb[n][0] = 0, comb[n][1] = 0, n++;
    comb[n][0] = 16, comb[n][1] = 0, n++;
    for (int t = 7; t >= 0; t--) {
        comb[n][0] = 2 * t + 2, comb[n][1] = 3, n++;
        comb[n][0] = 2 * t + 1, comb[n][1] = 3, n++;
        comb[n][0] = 2 * t + 1, comb[n][1] = 1, n++;
        comb[n][0] = 2 * t + 0.5, comb[n][1] = 1, n++;
    }
    n--; /* the last (0.5,1) is replaced by closing at (0,1) */
    comb[n][0] = 0, comb[n][1] = 1, n++;
    check_polygon("comb.obj", (const double(*)[2])comb, n);
    /* A spiral-ish concave polygon with collinear corners on its edges. */
    const double u[10][2] = {{0, 0}, {1, 0}, {2, 0}, {3, 0}, {3, 3}, {2, 3}, {2, 1}, {1, 1}, {1, 3}, {0, 3}};
    check_polygon("u.obj", u, 10);
}

static void test_degenerate_polygons(void **state)
{
    (void)state;
    /* All corners collinear, a self-intersecting pentagram and repeated corners: n-2 triangles
     * each, no crash. */
    kdrt_scene *s = load_text("degen.obj",
                              "v 0 0 0\nv 1 0 0\nv 2 0 0\nv 3 0 0\nv 4 0 0\nv 5 0 0\n"
                              "f 1 2 3 4 5 6\n"
                              "f 1 1 1 1\n",
                              NULL);
    assert_int_equal(info_of(s).triangle_count, 4 + 2);
    kdrt_scene_release(s);
    char text[1024];
    size_t len = 0;
    for (int i = 0; i < 5; i++) {
        double a = 2 * M_PI * i / 5;
        len += (size_t)snprintf(text + len, sizeof text - len, "v %.6f %.6f 0\n", cos(a), sin(a));
    }
    snprintf(text + len, sizeof text - len, "f 1 3 5 2 4\nf 1 2 3 1 4 5\n");
    s = load_text("star.obj", text, NULL);
    assert_int_equal(info_of(s).triangle_count, 3 + 4);
    kdrt_scene_release(s);
    /* a bow tie (self-intersecting quad) */
    s = load_text("bowtie.obj", "v 0 0 0\nv 1 1 0\nv 1 0 0\nv 0 1 0\nf 1 2 3 4\n", NULL);
    assert_int_equal(info_of(s).triangle_count, 2);
    kdrt_scene_release(s);
}

static void test_convex_polygon_fan(void **state)
{
    (void)state;
    double hex[12][2];
    for (int i = 0; i < 12; i++) {
        hex[i][0] = cos(2 * M_PI * i / 12);
        hex[i][1] = sin(2 * M_PI * i / 12);
    }
    check_polygon("dodecagon.obj", (const double(*)[2])hex, 12);
    const double quad[4][2] = {{0, 0}, {2, 0}, {2, 1}, {0, 1}};
    check_polygon("quad.obj", quad, 4);
}

/* ---------------------------------------------------------------------------------------- */
/* Materials                                                                                 */
/* ---------------------------------------------------------------------------------------- */

static const char *tri_with_mtl =
    "v 0 0 0\nv 1 0 0\nv 0 1 0\n"
    "usemtl red\nf 1 2 3\nusemtl blue\nf 1 2 3\nf 1 2 3\n";

static void test_mtllib_relative_to_obj(void **state)
{
    (void)state;
    write_file("mat/lib/colours.mtl",
               "newmtl red\nKd 1 0 0\n\nnewmtl blue\nKd 0 0 1\nKa 0.1\nNs 50\n");
    char text[512];
    snprintf(text, sizeof text, "mtllib colours.mtl\n%s", tri_with_mtl);
    kdrt_scene *s = NULL;
    /* loaded from wherever the process runs: the library path is relative to the OBJ */
    assert_int_equal(load_with(write_file("mat/lib/scene.obj", text), 0, NULL, &s), KDRT_OK);
    kdrt_scene_info info = info_of(s);
    assert_int_equal(info.material_count, 2);
    assert_string_equal(kdrt_scene_material_name(s, 0), "red");
    assert_string_equal(kdrt_scene_material_name(s, 1), "blue");
    kdrt_material m;
    assert_int_equal(kdrt_scene_get_material(s, 1, &m), KDRT_OK);
    assert_true(m.diffuse[2] == 1.0f && m.diffuse[0] == 0.0f);
    assert_true(m.ambient[0] == 0.1f && m.ambient[1] == 0.1f && m.ambient[2] == 0.1f); /* Ka r = r r r */
    assert_true(m.shininess == 50.0f);
    uint32_t mat;
    assert_int_equal(kdrt_scene_get_triangle(s, 0, NULL, &mat), KDRT_OK);
    assert_int_equal(mat, 0);
    assert_int_equal(kdrt_scene_get_triangle(s, 2, NULL, &mat), KDRT_OK);
    assert_int_equal(mat, 1);
    kdrt_scene_release(s);
}

static void test_mtllib_spaces_and_lists(void **state)
{
    (void)state;
    write_file("sp/my materials.mtl", "newmtl red\nKd 1 0 0\n");
    write_file("sp/a.mtl", "newmtl red\nKd 1 0 0\n");
    write_file("sp/b.mtl", "newmtl blue\nKd 0 0 1\n");
    char text[512];
    snprintf(text, sizeof text, "mtllib my materials.mtl\n%s", tri_with_mtl);
    warnings w;
    kdrt_scene *s = load_text("sp/spaces.obj", text, &w);
    assert_int_equal(info_of(s).material_count, 1);
    assert_int_equal(w.count, 1); /* blue is unknown */
    assert_non_null(strstr(w.all, "spaces.obj:7: unknown material 'blue'"));
    kdrt_scene_release(s);
    snprintf(text, sizeof text, "mtllib a.mtl b.mtl\n%s", tri_with_mtl);
    s = load_text("sp/list.obj", text, &w);
    assert_int_equal(info_of(s).material_count, 2);
    assert_int_equal(w.count, 0);
    kdrt_scene_release(s);
}

static void test_missing_mtl_warns(void **state)
{
    (void)state;
    char text[512];
    snprintf(text, sizeof text, "mtllib nowhere.mtl\n%s", tri_with_mtl);
    warnings w;
    kdrt_scene *s = load_text("nomtl.obj", text, &w);
    kdrt_scene_info info = info_of(s);
    assert_int_equal(info.triangle_count, 3);
    assert_int_equal(info.material_count, 0);
    assert_true(w.count >= 1);
    assert_int_equal(info.warning_count, (uint32_t)w.count);
    assert_non_null(strstr(w.all, "nomtl.obj:1: cannot open material library 'nowhere.mtl'"));
    assert_non_null(strstr(w.all, "No such file or directory"));
    uint32_t mat = 0;
    assert_int_equal(kdrt_scene_get_triangle(s, 0, NULL, &mat), KDRT_OK);
    assert_int_equal(mat, KDRT_INVALID_ID);
    kdrt_scene_release(s);
    /* without a callback the warnings are still counted */
    kdrt_scene *t = NULL;
    assert_int_equal(kdrt_scene_load(tmp_path("nomtl.obj"), NULL, &t), KDRT_OK);
    assert_int_equal(info_of(t).warning_count, (uint32_t)w.count);
    kdrt_scene_release(t);
}

static void test_unknown_usemtl(void **state)
{
    (void)state;
    write_file("um.mtl", "newmtl red\nKd 1 0 0\n");
    char text[512];
    snprintf(text, sizeof text, "mtllib um.mtl\n%susemtl blue\nf 1 2 3\n", tri_with_mtl);
    warnings w;
    kdrt_scene *s = load_text("um.obj", text, &w);
    assert_int_equal(w.count, 1); /* once per unknown name */
    assert_non_null(strstr(w.all, "um.obj:7: unknown material 'blue'; using the default material"));
    uint32_t mat = 0;
    assert_int_equal(kdrt_scene_get_triangle(s, 0, NULL, &mat), KDRT_OK);
    assert_int_equal(mat, 0);
    assert_int_equal(kdrt_scene_get_triangle(s, 1, NULL, &mat), KDRT_OK);
    assert_int_equal(mat, KDRT_INVALID_ID);
    kdrt_scene_release(s);
}

static void test_ignore_flags(void **state)
{
    (void)state;
    write_file("flags.mtl", "newmtl red\nKd 1 0 0\n");
    const char *p = write_file("flags.obj",
                               "mtllib flags.mtl\nmtllib missing.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\n"
                               "vt 0 0\nvn 0 0 1\nusemtl red\nusemtl nothing\nusemtl red\n"
                               "f 1/1/1 2/1/1 3/1/1\n");
    kdrt_scene *s = NULL;
    warnings w;
    assert_int_equal(load_with(p, 0, &w, &s), KDRT_OK);
    kdrt_scene_info info = info_of(s);
    assert_int_equal(info.material_count, 1);
    assert_int_equal(info.normal_count, 1);
    assert_int_equal(info.texcoord_count, 1);
    assert_int_equal(w.count, 2); /* missing.mtl, nothing */
    kdrt_scene_release(s);

    assert_int_equal(load_with(p, KDRT_LOAD_IGNORE_MTL, &w, &s), KDRT_OK);
    info = info_of(s);
    assert_int_equal(info.material_count, 0);
    assert_int_equal(w.count, 0);
    assert_null(s->tri_material);
    kdrt_scene_release(s);

    assert_int_equal(load_with(p, KDRT_LOAD_IGNORE_NORMALS, NULL, &s), KDRT_OK);
    info = info_of(s);
    assert_int_equal(info.normal_count, 0);
    assert_int_equal(info.texcoord_count, 1);
    assert_null(s->tri_normal);
    kdrt_scene_release(s);

    assert_int_equal(load_with(p, KDRT_LOAD_IGNORE_TEXCOORDS, NULL, &s), KDRT_OK);
    info = info_of(s);
    assert_int_equal(info.normal_count, 1);
    assert_int_equal(info.texcoord_count, 0);
    assert_null(s->tri_texcoord);
    kdrt_scene_release(s);

    /* ignored data is still checked: an out-of-range vn index is an error */
    expect_error("flags_bad.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1//2 2//1 3//1\n", KDRT_ERR_PARSE, 4,
                 "face normal index 2 out of range (0 normals)");
}

static kdrt_material load_one_material(const char *mtl_text, warnings *w)
{
    write_file("one.mtl", mtl_text);
    kdrt_scene *s = load_text("one.obj", "mtllib one.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl m\nf 1 2 3\n", w);
    kdrt_material m;
    assert_int_equal(info_of(s).material_count, 1);
    assert_int_equal(kdrt_scene_get_material(s, 0, &m), KDRT_OK);
    kdrt_scene_release(s);
    return m;
}

static void test_mtl_fields(void **state)
{
    (void)state;
    warnings w;
    kdrt_material m = load_one_material("# comment\nnewmtl m\r\n\tKa 0.1 0.2 0.3\n Kd 0.4 0.5 0.6 # note\n"
                                        "Ks 0.7 0.8 0.9\nKe 1 2 3\nTf 0.5 0.6 0.7\nNs 96\nNi 1.33\n"
                                        "d 0.25\nmap_Kd tex.png\nmap_Ks spec.png\nsharpness 60\n",
                                        &w);
    assert_true(m.ambient[0] == 0.1f && m.ambient[2] == 0.3f);
    assert_true(m.diffuse[1] == 0.5f);
    assert_true(m.specular[2] == 0.9f);
    assert_true(m.emission[2] == 3.0f);
    assert_true(m.transmission_filter[1] == 0.6f);
    assert_true(m.shininess == 96.0f);
    assert_true(m.ior == 1.33f);
    assert_true(fabsf(m.transparency - 0.75f) < 1e-6f);
    assert_int_equal(m.illum, 2);
    /* maps: one warning for all of them; sharpness: unknown */
    assert_int_equal(w.count, 2);
    assert_non_null(strstr(w.all, "one.mtl:11: texture maps"));
    assert_non_null(strstr(w.all, "one.mtl:13: unknown MTL statement 'sharpness'"));

    m = load_one_material("newmtl m\nd -halo 0.5\nTf xyz 1 1 1\nKd spectral file.rfl 1\n", &w);
    assert_true(m.transparency == 0.5f);
    assert_true(m.transmission_filter[0] == 1.0f);
    assert_true(m.diffuse[0] == 0.8f); /* spectral ignored: default kept */
    assert_int_equal(w.count, 2);
    m = load_one_material("newmtl m\nTr 0.3\n", NULL);
    assert_true(m.transparency == 0.3f);
    /* defaults for what is not given */
    m = load_one_material("newmtl m\n", NULL);
    kdrt_material d;
    kdrt_material_init(&d);
    assert_memory_equal(&m, &d, sizeof m);
}

static void test_mtl_illum_models(void **state)
{
    (void)state;
    char text[256];
    for (int illum = 0; illum <= 9; illum++) {
        snprintf(text, sizeof text, "newmtl m\nKd 0.5 0.5 0.5\nKs 0.2 0.6 0.4\nNi 1.5\nillum %d\n", illum);
        kdrt_material m = load_one_material(text, NULL);
        assert_int_equal(m.illum, illum);
        float refl = (illum >= 3) ? 0.6f : 0.0f;
        float spec = illum <= 1 ? 0.0f : 0.6f;
        float transp = (illum == 4 || illum == 6 || illum == 7 || illum == 9) ? 1.0f : 0.0f;
        float ior = (illum == 4 || illum == 9) ? 1.0f : 1.5f;
        assert_true(m.reflectivity == refl);
        assert_true(m.specular[1] == spec);
        assert_true(m.transparency == transp);
        assert_true(m.ior == ior);
    }
    /* glass without d/Tr: transparency is max(Tf) when Tf is given */
    kdrt_material m = load_one_material("newmtl m\nTf 0.2 0.9 0.4\nillum 7\n", NULL);
    assert_true(m.transparency == 0.9f);
    /* with d, d wins */
    m = load_one_material("newmtl m\nTf 0.2 0.9 0.4\nd 0.75\nillum 6\n", NULL);
    assert_true(m.transparency == 0.25f);
    /* illum 0 turns everything but Kd off */
    m = load_one_material("newmtl m\nKs 1 1 1\nd 0.5\nillum 0\n", NULL);
    assert_true(m.transparency == 0.0f && m.reflectivity == 0.0f && m.specular[0] == 0.0f);
    /* no illum: 2 */
    m = load_one_material("newmtl m\nKs 1 1 1\n", NULL);
    assert_int_equal(m.illum, 2);
    assert_true(m.reflectivity == 0.0f);
}

static void test_mtl_duplicate_name(void **state)
{
    (void)state;
    /* Decision: a later definition of the same name replaces the earlier one, keeping its index. */
    write_file("dup.mtl", "newmtl m\nKd 1 0 0\nnewmtl other\nKd 0 1 0\nnewmtl m\nKd 0 0 1\n");
    warnings w;
    kdrt_scene *s = load_text("dup.obj", "mtllib dup.mtl\n", &w);
    assert_int_equal(info_of(s).material_count, 2);
    kdrt_material m;
    assert_int_equal(kdrt_scene_get_material(s, 0, &m), KDRT_OK);
    assert_true(m.diffuse[2] == 1.0f && m.diffuse[0] == 0.0f);
    assert_string_equal(kdrt_scene_material_name(s, 0), "m");
    assert_int_equal(w.count, 1);
    assert_non_null(strstr(w.all, "defined again"));
    kdrt_scene_release(s);
}

static void test_mtl_bad_number(void **state)
{
    (void)state;
    const char *cases[][2] = {
        {"newmtl m\nKd 1 0 0\nKs 0.5 x 0.5\n", "bad number 'x'"},
        {"newmtl m\nNs\n", "missing number"},
        {"newmtl m\nNi 1.5 2\n", "unexpected '2'"},
        {"newmtl m\nd nan\n", "non-finite"},
        {"newmtl m\nillum 2.5\n", "bad number"},
        {"newmtl m\nKd 1 1\n", "missing number"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        write_file("bad.mtl", cases[i][0]);
        kdrt_scene *s = (kdrt_scene *)1;
        assert_int_equal(load_with(write_file("badmtl.obj", "v 0 0 0\nmtllib bad.mtl\n"), 0, NULL, &s),
                         KDRT_ERR_PARSE);
        assert_null(s);
        int line = i == 0 ? 3 : 2;
        char where[64];
        snprintf(where, sizeof where, "bad.mtl:%d: ", line);
        if (!strstr(kdrt_last_error(), where) || !strstr(kdrt_last_error(), cases[i][1]))
            fprintf(stderr, "case %zu: %s\n", i, kdrt_last_error());
        assert_non_null(strstr(kdrt_last_error(), where));
        assert_non_null(strstr(kdrt_last_error(), cases[i][1]));
    }
    write_file("bad.mtl", "newmtl\n");
    kdrt_scene *s = NULL;
    assert_int_equal(load_with(tmp_path("badmtl.obj"), 0, NULL, &s), KDRT_ERR_PARSE);
    assert_non_null(strstr(kdrt_last_error(), "bad.mtl:1: newmtl without a name"));
}

/* ---------------------------------------------------------------------------------------- */
/* Error classes                                                                             */
/* ---------------------------------------------------------------------------------------- */

static void test_error_bad_number(void **state)
{
    (void)state;
    expect_error("badnum.obj", "v 0 0 0\nv 1 0 0.5.5\n", KDRT_ERR_PARSE, 2, "bad number '0.5.5'");
    expect_error("badnum2.obj", "vn 1 2 3e\n", KDRT_ERR_PARSE, 1, "bad number '3e'");
    expect_error("badnum3.obj", "v 1 2 0x10\n", KDRT_ERR_PARSE, 1, "bad number");
    expect_error("badnum4.obj", "v 1,5 2 3\n", KDRT_ERR_PARSE, 1, "bad number");
    expect_error("badidx.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3.0\n", KDRT_ERR_PARSE, 4,
                 "bad face corner '3.0'");
    expect_error("badidx2.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999999\n",
                 KDRT_ERR_PARSE, 4, "bad face corner");
}

static void test_error_index_out_of_range(void **state)
{
    (void)state;
    expect_error("range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n\nf 1 2 9000\n", KDRT_ERR_PARSE, 5,
                 "face index 9000 out of range (3 vertices)");
    expect_error("range_vt.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/2 3/1\n", KDRT_ERR_PARSE, 5,
                 "face texcoord index 2 out of range (1 texcoords)");
    /* an index must refer to a vertex defined before the face */
    expect_error("range_fwd.obj", "v 0 0 0\nv 1 0 0\nf 1 2 3\nv 0 1 0\n", KDRT_ERR_PARSE, 3,
                 "face index 3 out of range (2 vertices)");
}

static void test_error_index_zero(void **state)
{
    (void)state;
    expect_error("zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", KDRT_ERR_PARSE, 4, "index 0");
    expect_error("zero_vn.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//0 2//1 3//1\n", KDRT_ERR_PARSE, 5,
                 "normal index 0");
}

static void test_error_too_few_vertices(void **state)
{
    (void)state;
    expect_error("few.obj", "v 0 0 0\nv 1 0 0\nf 1 2\n", KDRT_ERR_PARSE, 3, "face with 2 vertices");
    expect_error("few0.obj", "f\n", KDRT_ERR_PARSE, 1, "face with 0 vertices");
}

static void test_error_mixed_forms(void **state)
{
    (void)state;
    expect_error("mixed.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvt 0 0\nf 1//1 2/1/1 3//1\n",
                 KDRT_ERR_PARSE, 6, "face mixes corner forms 'v//vn' and 'v/vt/vn'");
    expect_error("mixed2.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1 2/1 3\n", KDRT_ERR_PARSE, 5,
                 "face mixes corner forms");
    expect_error("corner.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/ 2 3\n", KDRT_ERR_PARSE, 4, "bad face corner '1/'");
    expect_error("corner2.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1/1/1 2 3\n", KDRT_ERR_PARSE, 4, "bad face corner");
}

static void test_error_non_finite(void **state)
{
    (void)state;
    expect_error("nan.obj", "v 0 0 0\nv nan 0 0\n", KDRT_ERR_PARSE, 2, "non-finite coordinate");
    expect_error("inf.obj", "v -inf 0 0\n", KDRT_ERR_PARSE, 1, "non-finite coordinate");
    expect_error("inf2.obj", "vn 0 Infinity 0\n", KDRT_ERR_PARSE, 1, "non-finite coordinate");
    expect_error("big.obj", "v 0 0 1e39\n", KDRT_ERR_PARSE, 1, "non-finite coordinate");
    expect_error("big2.obj", "vt 1e999999999 0\n", KDRT_ERR_PARSE, 1, "non-finite coordinate");
}

static void test_error_overlong_line(void **state)
{
    (void)state;
    const char *p = tmp_path("overlong.obj");
    FILE *f = fopen(p, "wb");
    assert_non_null(f);
    fputs("v 0 0 0\nv 1 0 0\nv 0 1 0\nf", f);
    for (int i = 0; i < 100000; i++) fputs(" 1 2 3", f);
    fputs("\n", f);
    fclose(f);
    kdrt_scene *s = (kdrt_scene *)1;
    assert_int_equal(kdrt__obj_load_limited(p, NULL, 4096, &s), KDRT_ERR_LIMIT);
    assert_null(s);
    assert_non_null(strstr(kdrt_last_error(), "overlong.obj:4: line longer than 4096 bytes"));
    /* the same file within the default limit is fine */
    assert_int_equal(kdrt__obj_load_limited(p, NULL, 0, &s), KDRT_OK);
    assert_int_equal(info_of(s).triangle_count, 300000 - 2);
    kdrt_scene_release(s);
    remove(p);
}

static void test_fixture_l_shape(void **state)
{
    (void)state;
    /* A checked-in fixture: CRLF, o, mtllib next to the OBJ, v//vn hexagon. */
    char buf[4096];
    const char *p = kdrt_test_source_path("tests/data/obj/l-shape.obj", buf, sizeof buf);
    kdrt_scene *s = NULL;
    warnings w;
    assert_int_equal(load_with(p, 0, &w, &s), KDRT_OK);
    assert_int_equal(w.count, 0);
    kdrt_scene_info info = info_of(s);
    assert_int_equal(info.triangle_count, 4);
    assert_int_equal(info.normal_count, 1);
    assert_int_equal(info.group_count, 1);
    assert_int_equal(info.material_count, 1);
    assert_string_equal(kdrt_scene_material_name(s, 0), "clay");
    kdrt_material m;
    assert_int_equal(kdrt_scene_get_material(s, 0, &m), KDRT_OK);
    assert_true(m.diffuse[0] == 0.7f && m.illum == 1);
    double area = 0;
    for (uint64_t t = 0; t < info.triangle_count; t++) {
        float v[9];
        uint32_t mat;
        assert_int_equal(kdrt_scene_get_triangle(s, t, v, &mat), KDRT_OK);
        assert_int_equal(mat, 0);
        double cx = (v[0] + v[3] + v[6]) / 3, cy = (v[1] + v[4] + v[7]) / 3;
        assert_false(cx > 1 && cy > 1); /* nothing in the missing square */
        area += tri_area(v, NULL);
    }
    assert_true(fabs(area - 3.0) < 1e-6);
    kdrt_scene_release(s);
}

static void test_error_overlong_line_default_limit(void **state)
{
    (void)state;
    /* The real limit: a 257 MiB line of white-space-separated numbers. */
    const char *p = tmp_path("huge.obj");
    FILE *f = fopen(p, "wb");
    assert_non_null(f);
    fputs("v 0 0 0\nv", f);
    static char chunk[1 << 20];
    for (size_t i = 0; i + 2 <= sizeof chunk; i += 2) chunk[i] = ' ', chunk[i + 1] = '1';
    for (int i = 0; i < 257; i++) fwrite(chunk, 1, sizeof chunk, f);
    fputs("\n", f);
    fclose(f);
    kdrt_scene *s = (kdrt_scene *)1;
    assert_int_equal(kdrt_scene_load(p, NULL, &s), KDRT_ERR_LIMIT);
    assert_null(s);
    char expect[128];
    snprintf(expect, sizeof expect, "huge.obj:2: line longer than %zu bytes", KDRT__TEXT_MAX_LINE);
    assert_non_null(strstr(kdrt_last_error(), expect));
    remove(p);
}

static void test_error_binary_garbage(void **state)
{
    (void)state;
    const char *p = tmp_path("garbage.obj");
    FILE *f = fopen(p, "wb");
    assert_non_null(f);
    uint32_t x = 12345;
    for (int i = 0; i < 100000; i++) {
        x = x * 1664525u + 1013904223u;
        fputc((int)(x >> 24), f);
    }
    fclose(f);
    kdrt_scene *s = (kdrt_scene *)1;
    kdrt_status st = kdrt_scene_load(p, NULL, &s);
    assert_int_equal(st, KDRT_ERR_PARSE);
    assert_null(s);
    assert_non_null(strstr(kdrt_last_error(), "garbage.obj:"));
    /* NUL bytes inside a statement are not silently cut off */
    static const char nul[] = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\0 7\n";
    p = tmp_path("nul.obj");
    f = fopen(p, "wb");
    fwrite(nul, 1, sizeof nul - 1, f);
    fclose(f);
    assert_int_equal(kdrt_scene_load(p, NULL, &s), KDRT_ERR_PARSE);
    assert_non_null(strstr(kdrt_last_error(), "nul.obj:4: "));
    expect_error("ctl.obj", "v 0 0 0\n\x01\x02 1 2\n", KDRT_ERR_PARSE, 2, "not an OBJ statement");
}

static void test_error_directory(void **state)
{
    (void)state;
    kdrt_scene *s = (kdrt_scene *)1;
    assert_int_equal(kdrt_scene_load(kdrt_test_tmpdir(), NULL, &s), KDRT_ERR_IO);
    assert_null(s);
    char expect[512];
    snprintf(expect, sizeof expect, "%s: Is a directory", kdrt_test_tmpdir());
    assert_string_equal(kdrt_last_error(), expect);
}

static void test_error_missing_file(void **state)
{
    (void)state;
    kdrt_scene *s = (kdrt_scene *)1;
    const char *p = tmp_path("does-not-exist.obj");
    assert_int_equal(kdrt_scene_load(p, NULL, &s), KDRT_ERR_IO);
    assert_null(s);
    char expect[1100];
    snprintf(expect, sizeof expect, "%s: No such file or directory", p);
    assert_string_equal(kdrt_last_error(), expect);
}

static void test_invalid_arguments(void **state)
{
    (void)state;
    kdrt_scene *s = (kdrt_scene *)1;
    assert_int_equal(kdrt_scene_load(NULL, NULL, &s), KDRT_ERR_INVALID_ARGUMENT);
    assert_null(s);
    kdrt_load_options o;
    kdrt_load_options_init(&o);
    o.flags = 0x80;
    assert_int_equal(kdrt_scene_load("x.obj", &o, &s), KDRT_ERR_INVALID_ARGUMENT);
    kdrt_load_options_init(&o);
    o.reserved = 1;
    assert_int_equal(kdrt_scene_load("x.obj", &o, &s), KDRT_ERR_INVALID_ARGUMENT);
}

/* ---------------------------------------------------------------------------------------- */
/* Numbers                                                                                   */
/* ---------------------------------------------------------------------------------------- */

static bool parse_f(const char *text, float *v, bool *nf)
{
    const char *p = text, *end = text + strlen(text);
    bool ok = kdrt__parse_float(&p, end, v, nf);
    return ok && p == end;
}

static void test_parse_float_cases(void **state)
{
    (void)state;
    const char *good[] = {
        "0", "-0", "+1", "1.", ".5", "-.5", "1e5", "1E5", "-9.28E-4", "1e-06", "3.14159265358979323846",
        "123456789012345678901234567890", "0.000000000000000000000000000000000000001401298464",
        "1.17549435e-38", "3.4028234e38", "340282356779733661637539395458142568447.9", "1.00000005960464477539062499",
        "1.000000059604644775390625", "1.0000000596046447753906251", "16777217", "16777219", "0.500000029802322387695312",
        "0.1", "0.2",
        "0.30000000000000004", "7.0e-45", "00000000000000000000001.5", "1.000000000000000000000000001",
        "2.5e-22", "9007199254740993", "4.9e-324", "1e-400", "0e99999", "123.456e-3",
    };
    for (size_t i = 0; i < sizeof good / sizeof good[0]; i++) {
        float v = -1;
        bool nf;
        if (!parse_f(good[i], &v, &nf)) fprintf(stderr, "rejected %s\n", good[i]);
        assert_true(parse_f(good[i], &v, &nf));
        float expect = strtof(good[i], NULL);
        if (memcmp(&v, &expect, sizeof v) != 0) fprintf(stderr, "%s: %.9g vs %.9g\n", good[i], v, expect);
        assert_memory_equal(&v, &expect, sizeof v);
    }
    const char *bad[] = {"", "-", "+", ".", "e5", "1e", "1e+", "1..2", "0x10", "1.5x", "--1", "1,5", "abc"};
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        float v;
        bool nf = true;
        assert_false(parse_f(bad[i], &v, &nf));
        assert_false(nf);
    }
    const char *non_finite[] = {"nan", "-inf", "inf", "INF", "Infinity", "NaN", "nan(0x1)", "1e39", "-4e38"};
    for (size_t i = 0; i < sizeof non_finite / sizeof non_finite[0]; i++) {
        float v;
        bool nf = false;
        assert_false(parse_f(non_finite[i], &v, &nf));
        assert_true(nf);
    }
    /* "1.5/" stops at the slash (face corner syntax) */
    const char *s = "1.5/2", *p = s;
    float v;
    bool nf;
    assert_true(kdrt__parse_float(&p, s + 5, &v, &nf));
    assert_true(v == 1.5f && p == s + 3);
}

static void test_parse_float_round_trip(void **state)
{
    (void)state;
    /* Random floats printed with 9 significant digits must read back bit-exact; random doubles
     * printed with 6..17 digits must match strtof (correct rounding to float). */
    uint64_t x = 0x9E3779B97F4A7C15ull;
    char text[64];
    for (int i = 0; i < 200000; i++) {
        x ^= x << 13, x ^= x >> 7, x ^= x << 17;
        uint32_t bits = (uint32_t)(x >> 32);
        float f;
        memcpy(&f, &bits, sizeof f);
        if (!isfinite(f)) continue;
        snprintf(text, sizeof text, "%.9g", f);
        float back;
        bool nf;
        assert_true(parse_f(text, &back, &nf));
        if (back != f) fprintf(stderr, "%s -> %.9g, want %.9g\n", text, back, f);
        assert_true(back == f);
        double d = (double)(int64_t)x / 9.2e18 * pow(10.0, (double)(int)(x % 61) - 30);
        snprintf(text, sizeof text, "%.*g", 6 + (int)(x % 12), d);
        assert_true(parse_f(text, &back, &nf));
        float want = strtof(text, NULL);
        assert_memory_equal(&back, &want, sizeof back);
    }
}

static void test_parse_int(void **state)
{
    (void)state;
    const char *s = "12345";
    const char *p = s;
    int64_t v;
    assert_true(kdrt__parse_int(&p, s + 5, &v));
    assert_int_equal(v, 12345);
    s = "-7/";
    p = s;
    assert_true(kdrt__parse_int(&p, s + 3, &v));
    assert_int_equal(v, -7);
    assert_int_equal(*p, '/');
    const char *bad[] = {"", "-", "1.0", "12a", "99999999999999999999", "+"};
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        p = bad[i];
        assert_false(kdrt__parse_int(&p, bad[i] + strlen(bad[i]), &v));
    }
}

/* ---------------------------------------------------------------------------------------- */
/* Shared scenes                                                                             */
/* ---------------------------------------------------------------------------------------- */

typedef struct shared_scene {
    const char *file;
    uint64_t triangles;
    uint64_t vertices; /* 0: not listed */
    uint32_t materials;
    int normals;       /* 1 present, 0 absent, -1 not checked */
    int texcoords;
    float bounds_min[3], bounds_max[3]; /* from README.md; all zero: not listed */
} shared_scene;

static const shared_scene shared_scenes[] = {
    {"stanford-bunny.obj", 69451, 35947, 0, 0, 0, {-0.0947f, 0.0330f, -0.0619f}, {0.0610f, 0.1873f, 0.0588f}},
    {"armadillo.obj", 99976, 49990, 0, 0, 0, {-63.497f, -54.220f, -57.715f}, {63.517f, 97.087f, 57.697f}},
    {"dragon.obj", 100000, 50000, 0, 0, 0, {-7.0467f, 0.0f, -3.1513f}, {7.0467f, 9.9399f, 3.1513f}},
    {"happy-buddha.obj", 100000, 49950, 0, 0, 0, {-0.4610f, -1.0022f, -0.3239f}, {0.3522f, 0.9775f, 0.4902f}},
    {"teapot.obj", 6320, 3644, 0, 0, 0, {-3.0f, 0.0f, -2.0f}, {3.434f, 3.150f, 2.0f}},
    {"suzanne.obj", 968, 507, 0, 1, 0, {-3.8613f, 0.2673f, 3.2523f}, {-1.1269f, 2.2361f, 4.9555f}},
    {"cow.obj", 5804, 2903, 0, 0, 0, {-4.4458f, -3.6370f, -1.7014f}, {5.9981f, 2.7597f, 1.7014f}},
    {"spot/spot_triangulated.obj", 5856, 2930, 0, 0, 1, {-0.4716f, -0.7368f, -0.6689f}, {0.4716f, 0.9536f, 1.0490f}},
    {"spot/spot_quadrangulated.obj", 5856, 2930, 0, 0, 1, {-0.4716f, -0.7368f, -0.6689f}, {0.4716f, 0.9536f, 1.0490f}},
    {"cornell-box/CornellBox-Original.obj", 36, 72, 8, 0, 0, {-1.02f, 0.0f, -1.04f}, {1.00f, 1.99f, 0.99f}},
    {"cornell-box/CornellBox-Water.obj", 7088, 3666, 9, 1, 1, {-1.02f, 0.0f, -1.04f}, {1.0041f, 1.59f, 0.99f}},
    {"sibenik/sibenik.obj", 75284, 40981, 0, 0, 0, {-20.141f, -15.312f, -8.497f}, {20.141f, 15.300f, 8.497f}},
    {"sponza-dabrovic.obj.gz", 66454, 39999, 0, 1, 1, {-17.403f, -0.907f, -7.799f}, {17.417f, 15.653f, 7.802f}},
    {"dragon-400k.obj.gz", 400000, 0, 0, 0, 0, {0, 0, 0}, {0, 0, 0}},
    {"dragon-1600k.obj.gz", 1600000, 0, 0, 0, 0, {0, 0, 0}, {0, 0, 0}},
    {"showcase/showcase.obj.gz", 584114, 0, 11, -1, -1, {-4, 0, -4}, {4, 4, 4}},
};

static void test_shared_scenes(void **state)
{
    (void)state;
    int loaded = 0;
    for (size_t i = 0; i < sizeof shared_scenes / sizeof shared_scenes[0]; i++) {
        const shared_scene *e = &shared_scenes[i];
        char buf[4096];
        const char *p = kdrt_test_scene_path(e->file, buf, sizeof buf);
        if (!p) continue;
        kdrt_scene *s = NULL;
        warnings w;
        kdrt_status st = load_with(p, 0, &w, &s);
        if (st) fprintf(stderr, "%s: %s\n", e->file, kdrt_last_error());
        assert_int_equal(st, KDRT_OK);
        kdrt_scene_info info = info_of(s);
        if (info.triangle_count != e->triangles || (e->vertices && info.vertex_count != e->vertices))
            fprintf(stderr, "%s: %llu triangles, %llu vertices\n", e->file,
                    (unsigned long long)info.triangle_count, (unsigned long long)info.vertex_count);
        assert_int_equal(info.triangle_count, e->triangles);
        if (e->vertices) assert_int_equal(info.vertex_count, e->vertices);
        assert_int_equal(info.material_count, e->materials);
        if (e->normals >= 0) assert_int_equal(info.normal_count > 0, e->normals);
        if (e->texcoords >= 0) assert_int_equal(info.texcoord_count > 0, e->texcoords);
        /* the README says every mtllib is present and no texture maps are used */
        if (w.count) fprintf(stderr, "%s warnings:\n%s", e->file, w.all);
        assert_int_equal(w.count, 0);
        bool listed = e->bounds_min[0] != 0 || e->bounds_max[0] != 0;
        for (int k = 0; k < 3 && listed; k++) {
            /* README bounds are rounded to the digits shown */
            float tol = 0.002f * (fabsf(e->bounds_max[k] - e->bounds_min[k]) + 1e-3f);
            if (strstr(e->file, "showcase")) tol = 0.05f; /* room size, not exact bounds */
            assert_true(fabsf(info.bounds_min[k] - e->bounds_min[k]) <= tol);
            assert_true(fabsf(info.bounds_max[k] - e->bounds_max[k]) <= tol);
        }
        kdrt_scene_release(s);
        loaded++;
    }
    if (!loaded) skip();
}

static void test_cornell_box_materials(void **state)
{
    (void)state;
    char buf[4096];
    const char *p = kdrt_test_scene_path("cornell-box/CornellBox-Original.obj", buf, sizeof buf);
    if (!p) skip();
    kdrt_scene *s = NULL;
    assert_int_equal(kdrt_scene_load(p, NULL, &s), KDRT_OK);
    /* the light has Ke; every triangle has a material; negative indices resolved in range */
    uint32_t light = KDRT_INVALID_ID;
    for (uint32_t i = 0; i < info_of(s).material_count; i++) {
        kdrt_material m;
        assert_int_equal(kdrt_scene_get_material(s, i, &m), KDRT_OK);
        if (m.emission[0] > 0) light = i;
    }
    assert_int_not_equal(light, KDRT_INVALID_ID);
    assert_string_equal(kdrt_scene_material_name(s, light), "light");
    for (uint64_t t = 0; t < info_of(s).triangle_count; t++) {
        uint32_t m;
        assert_int_equal(kdrt_scene_get_triangle(s, t, NULL, &m), KDRT_OK);
        assert_true(m < 8);
    }
    kdrt_scene_release(s);
    p = kdrt_test_scene_path("cornell-box/CornellBox-Water.obj", buf, sizeof buf);
    if (!p) return;
    assert_int_equal(kdrt_scene_load(p, NULL, &s), KDRT_OK);
    int glass = 0, mirror = 0;
    for (uint32_t i = 0; i < info_of(s).material_count; i++) {
        kdrt_material m;
        assert_int_equal(kdrt_scene_get_material(s, i, &m), KDRT_OK);
        if (m.illum == 7) {
            glass++;
            assert_true(m.transparency > 0 && m.ior > 1);
        }
        if (m.illum == 5) {
            mirror++;
            assert_true(m.reflectivity > 0);
        }
    }
    assert_true(glass >= 2 && mirror >= 1);
    kdrt_scene_release(s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_triangle),
        cmocka_unit_test(test_empty_file_is_empty_scene),
        cmocka_unit_test(test_vertex_extra_numbers),
        cmocka_unit_test(test_texcoords),
        cmocka_unit_test(test_face_forms),
        cmocka_unit_test(test_faces_with_and_without_normals),
        cmocka_unit_test(test_negative_indices),
        cmocka_unit_test(test_unreferenced_normals_dropped),
        cmocka_unit_test(test_groups),
        cmocka_unit_test(test_skipped_and_unknown_keywords),
        cmocka_unit_test(test_crlf_tabs_bom_trailing_space),
        cmocka_unit_test(test_line_continuation_joins),
        cmocka_unit_test(test_long_comment_streamed),
        cmocka_unit_test(test_long_face_line),
        cmocka_unit_test(test_gzip_by_magic),
        cmocka_unit_test(test_concave_l_hexagon),
        cmocka_unit_test(test_concave_quad_and_comb),
        cmocka_unit_test(test_degenerate_polygons),
        cmocka_unit_test(test_convex_polygon_fan),
        cmocka_unit_test(test_mtllib_relative_to_obj),
        cmocka_unit_test(test_mtllib_spaces_and_lists),
        cmocka_unit_test(test_missing_mtl_warns),
        cmocka_unit_test(test_unknown_usemtl),
        cmocka_unit_test(test_ignore_flags),
        cmocka_unit_test(test_mtl_fields),
        cmocka_unit_test(test_mtl_illum_models),
        cmocka_unit_test(test_mtl_duplicate_name),
        cmocka_unit_test(test_mtl_bad_number),
        cmocka_unit_test(test_error_bad_number),
        cmocka_unit_test(test_error_index_out_of_range),
        cmocka_unit_test(test_error_index_zero),
        cmocka_unit_test(test_error_too_few_vertices),
        cmocka_unit_test(test_error_mixed_forms),
        cmocka_unit_test(test_error_non_finite),
        cmocka_unit_test(test_error_overlong_line),
        cmocka_unit_test(test_error_overlong_line_default_limit),
        cmocka_unit_test(test_error_binary_garbage),
        cmocka_unit_test(test_error_directory),
        cmocka_unit_test(test_error_missing_file),
        cmocka_unit_test(test_invalid_arguments),
        cmocka_unit_test(test_fixture_l_shape),
        cmocka_unit_test(test_parse_float_cases),
        cmocka_unit_test(test_parse_float_round_trip),
        cmocka_unit_test(test_parse_int),
        cmocka_unit_test(test_shared_scenes),
        cmocka_unit_test(test_cornell_box_materials),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
