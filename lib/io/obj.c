/* obj.c - Wavefront OBJ reader: vertices, faces (triangulated), groups and material libraries.
 *
 * One pass over the streamed text (io/text.c), parsing each line in place. Positions go straight
 * into the scene; normals and texture coordinates too, and are dropped at the end when no face
 * referenced them, so the scene holds only what the file uses. Polygons are triangulated by a fan
 * when convex (checked in O(n)) and by ear clipping in the plane of their Newell normal
 * otherwise. */
#include "io/obj.h"

#include "io/mtl.h"
#include "io/text.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

/* Ear clipping is O(n^2) per polygon; past this many corners a concave polygon is fanned (with a
 * warning) so that one pathological line cannot stall a load for minutes. */
#define KDRT__EAR_CLIP_MAX 8192u

typedef struct obj_corner {
    uint32_t v, vt, vn;
} obj_corner;

/* Corner forms; one face must use one form throughout. */
enum { FORM_V = 0, FORM_V_VT = 1, FORM_V_VN = 2, FORM_V_VT_VN = 3 };
static const char *const form_names[4] = {"v", "v/vt", "v//vn", "v/vt/vn"};

/* Statements of the OBJ format for curves, surfaces, points, lines and display attributes,
 * which a triangle ray tracer has no use for: skipped with one warning per keyword. */
static const char *const skipped_keywords[] = {
    "l", "p", "vp", "cstype", "deg", "bmat", "step", "curv", "curv2", "surf", "parm", "trim",
    "hole", "scrv", "sp", "end", "con", "mg", "lod", "bevel", "c_interp", "d_interp", "usemap",
    "maplib", "shadow_obj", "trace_obj", "ctech", "stech", "call", "csh", "res",
};
#define SKIPPED_COUNT (sizeof skipped_keywords / sizeof skipped_keywords[0])

typedef struct obj_reader {
    kdrt__text text;
    const char *path;
    char *dir;                    /* directory part of path, with its trailing '/', or "" */
    const kdrt_load_options *options;
    kdrt_scene *scene;
    bool ignore_normals, ignore_texcoords, ignore_mtl;
    uint64_t normals_seen, texcoords_seen; /* vn / vt statements read, stored or not */
    uint32_t material;            /* current usemtl, KDRT_INVALID_ID = default */

    obj_corner *corners;          /* scratch for the face being read */
    size_t corner_cap;
    double *xy;                   /* scratch: corners projected to 2D */
    uint32_t *links;              /* scratch: prev, next, reflex flag per corner */
    size_t poly_cap;

    char **unknown_materials;     /* usemtl names already warned about */
    size_t unknown_material_count, unknown_material_cap;
    bool warned_skipped[SKIPPED_COUNT];
    char warned_unknown[16][24];
    int warned_unknown_count;
    bool warned_big_concave;
} obj_reader;

/* ---------------------------------------------------------------------------------------- */
/* Messages                                                                                  */
/* ---------------------------------------------------------------------------------------- */

static kdrt_status fail_at(obj_reader *r, kdrt_status code, const char *fmt, ...) KDRT__PRINTF(3, 4);
static kdrt_status fail_at(obj_reader *r, kdrt_status code, const char *fmt, ...)
{
    char what[768];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(what, sizeof what, fmt, ap);
    va_end(ap);
    return kdrt__fail(code, "%s:%llu: %s", r->path, (unsigned long long)r->text.line, what);
}

static void warn_at(obj_reader *r, const char *fmt, ...) KDRT__PRINTF(2, 3);
static void warn_at(obj_reader *r, const char *fmt, ...)
{
    char what[768];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(what, sizeof what, fmt, ap);
    va_end(ap);
    kdrt__warn(r->options, &r->scene->warning_count, "%s:%llu: %s", r->path,
               (unsigned long long)r->text.line, what);
}

static int clip40(size_t n) { return n > 40 ? 40 : (int)n; }

static kdrt_status bad_number(obj_reader *r, const char *what, const char *at, const char *end,
                              bool non_finite)
{
    if (non_finite) return fail_at(r, KDRT_ERR_PARSE, "non-finite coordinate in '%s'", what);
    size_t n = kdrt__token_length(at, end);
    if (n == 0) return fail_at(r, KDRT_ERR_PARSE, "'%s' has too few numbers", what);
    return fail_at(r, KDRT_ERR_PARSE, "bad number '%.*s' in '%s'", clip40(n), at, what);
}

/* ---------------------------------------------------------------------------------------- */
/* Vertex data                                                                               */
/* ---------------------------------------------------------------------------------------- */

/* Read between min and max numbers into out (at most `keep` are stored); the rest of the line
 * must be empty or a comment. Returns the count read in *count. */
static kdrt_status numbers(obj_reader *r, const char *what, const char *p, const char *end,
                           int min, int max, int keep, float *out, int *count)
{
    int n = 0;
    for (;;) {
        p = kdrt__skip_space(p, end);
        if (p == end || *p == '#') break;
        if (n == max)
            return fail_at(r, KDRT_ERR_PARSE, "'%s' takes at most %d numbers", what, max);
        float v;
        bool non_finite;
        const char *at = p;
        if (!kdrt__parse_float(&p, end, &v, &non_finite)) return bad_number(r, what, at, end, non_finite);
        if (n < keep) out[n] = v;
        n++;
    }
    if (n < min) return fail_at(r, KDRT_ERR_PARSE, "'%s' needs at least %d numbers, got %d", what, min, n);
    *count = n;
    return KDRT_OK;
}

static kdrt_status read_vertex(obj_reader *r, const char *p, const char *end)
{
    /* x y z, then an optional w or r g b (or w r g b in some exporters): 3..7 numbers. */
    float xyz[3];
    int n;
    kdrt_status st = numbers(r, "v", p, end, 3, 7, 3, xyz, &n);
    if (st) return st;
    return kdrt__scene_push_position(r->scene, xyz);
}

static kdrt_status read_normal(obj_reader *r, const char *p, const char *end)
{
    float n3[3];
    int n;
    kdrt_status st = numbers(r, "vn", p, end, 3, 3, 3, n3, &n);
    if (st) return st;
    r->normals_seen++;
    if (r->ignore_normals) return KDRT_OK;
    return kdrt__scene_push_normal(r->scene, n3);
}

static kdrt_status read_texcoord(obj_reader *r, const char *p, const char *end)
{
    float uvw[2] = {0.0f, 0.0f};
    int n;
    kdrt_status st = numbers(r, "vt", p, end, 1, 3, 2, uvw, &n);
    if (st) return st;
    r->texcoords_seen++;
    if (r->ignore_texcoords) return KDRT_OK;
    return kdrt__scene_push_texcoord(r->scene, uvw);
}

/* ---------------------------------------------------------------------------------------- */
/* Triangulation                                                                             */
/* ---------------------------------------------------------------------------------------- */

static kdrt_status emit(obj_reader *r, int form, size_t a, size_t b, size_t c)
{
    const obj_corner *k = r->corners;
    uint32_t v[3] = {k[a].v, k[b].v, k[c].v};
    uint32_t vt[3] = {k[a].vt, k[b].vt, k[c].vt};
    uint32_t vn[3] = {k[a].vn, k[b].vn, k[c].vn};
    bool has_vt = (form == FORM_V_VT || form == FORM_V_VT_VN) && !r->ignore_texcoords;
    bool has_vn = (form == FORM_V_VN || form == FORM_V_VT_VN) && !r->ignore_normals;
    return kdrt__scene_push_triangle(r->scene, v, has_vn ? vn : NULL, has_vt ? vt : NULL, r->material);
}

static kdrt_status fan(obj_reader *r, int form, size_t n)
{
    kdrt_status st = KDRT_OK;
    for (size_t i = 1; i + 1 < n && !st; i++) st = emit(r, form, 0, i, i + 1);
    return st;
}

/* Twice the signed area of (a, b, c) in the projection plane: > 0 for a left turn. */
static inline double orient2d(const double *a, const double *b, const double *c)
{
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
}

/* Project the polygon onto the coordinate plane most nearly perpendicular to its Newell normal
 * (Newell's method: robust for non-planar and concave polygons), oriented counter-clockwise.
 * Returns false when the polygon has no area in any plane. */
static bool project(obj_reader *r, size_t n)
{
    const float *pos = r->scene->positions;
    const float *o = pos + 3 * (size_t)r->corners[0].v; /* origin, against cancellation */
    double nrm[3] = {0, 0, 0};
    for (size_t i = 0; i < n; i++) {
        const float *a = pos + 3 * (size_t)r->corners[i].v;
        const float *b = pos + 3 * (size_t)r->corners[i + 1 < n ? i + 1 : 0].v;
        double ax = (double)a[0] - o[0], ay = (double)a[1] - o[1], az = (double)a[2] - o[2];
        double bx = (double)b[0] - o[0], by = (double)b[1] - o[1], bz = (double)b[2] - o[2];
        nrm[0] += (ay - by) * (az + bz);
        nrm[1] += (az - bz) * (ax + bx);
        nrm[2] += (ax - bx) * (ay + by);
    }
    int axis = 0;
    if (fabs(nrm[1]) > fabs(nrm[axis])) axis = 1;
    if (fabs(nrm[2]) > fabs(nrm[axis])) axis = 2;
    if (!(fabs(nrm[axis]) > 0)) return false;
    /* Dropping `axis` and keeping the next two in cyclic order keeps the orientation of the
     * normal's component; mirror u when it is negative so the polygon turns left. */
    int u = (axis + 1) % 3, w = (axis + 2) % 3;
    double flip = nrm[axis] < 0 ? -1.0 : 1.0;
    for (size_t i = 0; i < n; i++) {
        const float *a = pos + 3 * (size_t)r->corners[i].v;
        r->xy[2 * i] = flip * ((double)a[u] - o[u]);
        r->xy[2 * i + 1] = (double)a[w] - o[w];
    }
    return true;
}

/* O(n) convexity test of the projected, counter-clockwise polygon: no right turn, and the edge
 * directions change sign at most twice in each coordinate (which rules out star polygons that
 * turn left everywhere but wind more than once). */
static bool is_convex(const double *xy, size_t n)
{
    int first[2] = {0, 0}, last[2] = {0, 0}, flips[2] = {0, 0};
    for (size_t i = 0; i < n; i++) {
        const double *a = xy + 2 * (i ? i - 1 : n - 1);
        const double *b = xy + 2 * i;
        const double *c = xy + 2 * (i + 1 < n ? i + 1 : 0);
        if (orient2d(a, b, c) < 0) return false;
        for (int k = 0; k < 2; k++) {
            double d = c[k] - b[k];
            int s = (d > 0) - (d < 0);
            if (!s) continue;
            if (last[k] && s != last[k]) flips[k]++;
            if (!first[k]) first[k] = s;
            last[k] = s;
        }
    }
    for (int k = 0; k < 2; k++)
        if (first[k] && last[k] != first[k]) flips[k]++;
    return flips[0] <= 2 && flips[1] <= 2;
}

static bool same_point(const double *a, const double *b) { return a[0] == b[0] && a[1] == b[1]; }

/* Is corner i an ear of the remaining polygon? Strict: a proper left turn with no reflex corner
 * inside or on the triangle. Relaxed (when no strict ear exists, as in degenerate or
 * self-intersecting input): collinear turns allowed and only corners strictly inside block. */
static bool is_ear(const double *xy, const uint32_t *prev, const uint32_t *next, const uint32_t *reflex,
                   uint32_t i, bool relaxed)
{
    uint32_t a = prev[i], c = next[i];
    const double *pa = xy + 2 * a, *pb = xy + 2 * i, *pc = xy + 2 * c;
    double turn = orient2d(pa, pb, pc);
    if (relaxed ? turn < 0 : turn <= 0) return false;
    /* Only reflex corners can be inside an ear of a simple polygon (Meisters' two ears
     * theorem and its usual proof), so convex corners need not be tested. */
    for (uint32_t j = next[c]; j != a; j = next[j]) {
        if (!reflex[j]) continue;
        const double *p = xy + 2 * j;
        if (same_point(p, pa) || same_point(p, pb) || same_point(p, pc)) continue;
        double d1 = orient2d(pa, pb, p), d2 = orient2d(pb, pc, p), d3 = orient2d(pc, pa, p);
        if (relaxed ? (d1 > 0 && d2 > 0 && d3 > 0) : (d1 >= 0 && d2 >= 0 && d3 >= 0)) return false;
    }
    return true;
}

static kdrt_status ear_clip(obj_reader *r, int form, size_t n)
{
    const double *xy = r->xy;
    uint32_t *prev = r->links, *next = r->links + n, *reflex = r->links + 2 * n;
    for (size_t i = 0; i < n; i++) {
        prev[i] = (uint32_t)(i ? i - 1 : n - 1);
        next[i] = (uint32_t)(i + 1 < n ? i + 1 : 0);
    }
    for (size_t i = 0; i < n; i++)
        reflex[i] = orient2d(xy + 2 * prev[i], xy + 2 * i, xy + 2 * next[i]) <= 0;
    size_t remaining = n, stall = 0;
    uint32_t i = 0;
    bool relaxed = false;
    kdrt_status st = KDRT_OK;
    while (remaining > 3 && !st) {
        if (is_ear(xy, prev, next, reflex, i, relaxed)) {
            uint32_t a = prev[i], c = next[i];
            st = emit(r, form, a, i, c);
            next[a] = c;
            prev[c] = a;
            remaining--;
            reflex[a] = orient2d(xy + 2 * prev[a], xy + 2 * a, xy + 2 * c) <= 0;
            reflex[c] = orient2d(xy + 2 * a, xy + 2 * c, xy + 2 * next[c]) <= 0;
            i = a;
            stall = 0;
            relaxed = false;
        } else {
            i = next[i];
            if (++stall > remaining) {
                if (relaxed) break;
                relaxed = true;
                stall = 0;
            }
        }
    }
    if (st) return st;
    if (remaining == 3) return emit(r, form, prev[i], i, next[i]);
    /* No ear at all, even relaxed: fan the rest so the face still yields n - 2 triangles. */
    for (uint32_t j = next[i]; next[j] != i && !st; j = next[j]) st = emit(r, form, i, j, next[j]);
    return st;
}

static kdrt_status triangulate(obj_reader *r, int form, size_t n)
{
    if (n == 3) return emit(r, form, 0, 1, 2);
    if (n > r->poly_cap) {
        size_t cap = r->poly_cap ? r->poly_cap : 64;
        while (cap < n) cap *= 2;
        double *xy = kdrt__realloc_array(r->xy, cap, 2 * sizeof(double));
        if (!xy) return fail_at(r, KDRT_ERR_OUT_OF_MEMORY, "out of memory triangulating a %zu-gon", n);
        r->xy = xy;
        uint32_t *links = kdrt__realloc_array(r->links, cap, 3 * sizeof(uint32_t));
        if (!links) return fail_at(r, KDRT_ERR_OUT_OF_MEMORY, "out of memory triangulating a %zu-gon", n);
        r->links = links;
        r->poly_cap = cap;
    }
    if (!project(r, n) || is_convex(r->xy, n)) return fan(r, form, n);
    if (n > KDRT__EAR_CLIP_MAX) {
        if (!r->warned_big_concave) {
            r->warned_big_concave = true;
            warn_at(r, "concave polygon with %zu corners (more than %u) triangulated as a fan", n,
                    KDRT__EAR_CLIP_MAX);
        }
        return fan(r, form, n);
    }
    return ear_clip(r, form, n);
}

/* ---------------------------------------------------------------------------------------- */
/* Faces                                                                                     */
/* ---------------------------------------------------------------------------------------- */

/* OBJ index k (1-based, or negative: relative to the end) of `count` elements to 0-based. */
static kdrt_status resolve(obj_reader *r, int64_t k, uint64_t count, const char *kind,
                           const char *plural, uint32_t *out)
{
    if (k > 0 && (uint64_t)k <= count) {
        *out = (uint32_t)(k - 1);
        return KDRT_OK;
    }
    if (k < 0 && (uint64_t)(-k) <= count) {
        *out = (uint32_t)(count - (uint64_t)(-k));
        return KDRT_OK;
    }
    if (k == 0)
        return fail_at(r, KDRT_ERR_PARSE, "face %sindex 0 (OBJ indices start at 1)", kind);
    return fail_at(r, KDRT_ERR_PARSE, "face %sindex %lld out of range (%llu %s)", kind, (long long)k,
                   (unsigned long long)count, plural);
}

static kdrt_status bad_corner(obj_reader *r, const char *tok, const char *end)
{
    return fail_at(r, KDRT_ERR_PARSE, "bad face corner '%.*s'", clip40(kdrt__token_length(tok, end)), tok);
}

static kdrt_status read_face(obj_reader *r, const char *p, const char *end)
{
    size_t n = 0;
    int form = -1;
    const uint64_t vertices = r->scene->vertex_count;
    kdrt_status st;
    for (;;) {
        p = kdrt__skip_space(p, end);
        if (p == end || *p == '#') break;
        if (n == r->corner_cap) {
            size_t cap = r->corner_cap;
            if (!kdrt__grow((void **)&r->corners, &cap, n + 1, sizeof(obj_corner)))
                return fail_at(r, KDRT_ERR_OUT_OF_MEMORY, "out of memory reading a face");
            r->corner_cap = cap;
        }
        const char *tok = p;
        int64_t iv, it = 0, in = 0;
        int f = FORM_V;
        if (!kdrt__parse_int(&p, end, &iv)) return bad_corner(r, tok, end);
        if (p < end && *p == '/') {
            p++;
            if (p < end && *p == '/') {
                p++;
                if (!kdrt__parse_int(&p, end, &in)) return bad_corner(r, tok, end);
                f = FORM_V_VN;
            } else {
                if (!kdrt__parse_int(&p, end, &it)) return bad_corner(r, tok, end);
                f = FORM_V_VT;
                if (p < end && *p == '/') {
                    p++;
                    if (!kdrt__parse_int(&p, end, &in)) return bad_corner(r, tok, end);
                    f = FORM_V_VT_VN;
                }
            }
        }
        if (p < end && !kdrt__is_space(*p)) return bad_corner(r, tok, end);
        if (form != f) {
            if (form >= 0)
                return fail_at(r, KDRT_ERR_PARSE, "face mixes corner forms '%s' and '%s'",
                               form_names[form], form_names[f]);
            form = f;
        }
        obj_corner *k = &r->corners[n];
        if ((st = resolve(r, iv, vertices, "", "vertices", &k->v))) return st;
        k->vt = k->vn = KDRT_INVALID_ID;
        if (f == FORM_V_VT || f == FORM_V_VT_VN)
            if ((st = resolve(r, it, r->texcoords_seen, "texcoord ", "texcoords", &k->vt))) return st;
        if (f == FORM_V_VN || f == FORM_V_VT_VN)
            if ((st = resolve(r, in, r->normals_seen, "normal ", "normals", &k->vn))) return st;
        n++;
    }
    if (n < 3) return fail_at(r, KDRT_ERR_PARSE, "face with %zu vertices (at least 3 needed)", n);
    return triangulate(r, form, n);
}

/* ---------------------------------------------------------------------------------------- */
/* Materials and groups                                                                      */
/* ---------------------------------------------------------------------------------------- */

static kdrt_status load_library(obj_reader *r, const char *name, size_t len)
{
    size_t dlen = name[0] == '/' ? 0 : strlen(r->dir);
    char *full = malloc(dlen + len + 1);
    if (!full) return fail_at(r, KDRT_ERR_OUT_OF_MEMORY, "out of memory");
    memcpy(full, r->dir, dlen);
    memcpy(full + dlen, name, len);
    full[dlen + len] = '\0';
    bool missing;
    kdrt_status st = kdrt__mtl_load(full, r->options, r->scene, &missing);
    if (!st && missing) {
        /* Its materials become the default material: usemtl of their names will warn too. */
        warn_at(r, "cannot open material library '%.*s' (%s); its materials use the default", (int)len,
                name, kdrt_last_error());
        kdrt__clear_error();
    }
    free(full);
    return st;
}

static bool file_exists(const obj_reader *r, const char *name, size_t len)
{
    size_t dlen = name[0] == '/' ? 0 : strlen(r->dir);
    char *full = malloc(dlen + len + 1);
    if (!full) return false;
    memcpy(full, r->dir, dlen);
    memcpy(full + dlen, name, len);
    full[dlen + len] = '\0';
    struct stat sb;
    bool ok = stat(full, &sb) == 0 && !S_ISDIR(sb.st_mode);
    free(full);
    return ok;
}

static kdrt_status read_mtllib(obj_reader *r, const char *p, const char *end)
{
    p = kdrt__skip_space(p, end);
    if (p == end) {
        warn_at(r, "mtllib without a file name");
        return KDRT_OK;
    }
    if (r->ignore_mtl) return KDRT_OK;
    /* "mtllib a.mtl b.mtl" lists several files, but file names may contain spaces: prefer the
     * whole rest of the line when such a file exists. */
    size_t len = (size_t)(end - p);
    if (kdrt__token_length(p, end) == len || file_exists(r, p, len)) return load_library(r, p, len);
    while (p < end) {
        size_t n = kdrt__token_length(p, end);
        kdrt_status st = load_library(r, p, n);
        if (st) return st;
        p = kdrt__skip_space(p + n, end);
    }
    return KDRT_OK;
}

static kdrt_status read_usemtl(obj_reader *r, const char *p, const char *end)
{
    p = kdrt__skip_space(p, end);
    r->material = KDRT_INVALID_ID;
    if (r->ignore_mtl) return KDRT_OK;
    if (p == end) {
        warn_at(r, "usemtl without a name; using the default material");
        return KDRT_OK;
    }
    size_t len = (size_t)(end - p);
    /* Names are compared as NUL-terminated strings; the line is ours to modify only within
     * [begin, end), so copy (rare: once per usemtl, not per face). */
    char small[128];
    char *name = len < sizeof small ? small : malloc(len + 1);
    if (!name) return fail_at(r, KDRT_ERR_OUT_OF_MEMORY, "out of memory");
    memcpy(name, p, len);
    name[len] = '\0';
    uint32_t idx = kdrt__scene_find_material(r->scene, name);
    kdrt_status st = KDRT_OK;
    if (idx != KDRT_INVALID_ID) {
        r->material = idx;
    } else {
        bool warned = false;
        for (size_t i = 0; i < r->unknown_material_count && !warned; i++)
            warned = strcmp(r->unknown_materials[i], name) == 0;
        if (!warned) {
            warn_at(r, "unknown material '%s'; using the default material", name);
            size_t cap = r->unknown_material_cap;
            char *copy = malloc(len + 1);
            if (!copy || !kdrt__grow((void **)&r->unknown_materials, &cap, r->unknown_material_count + 1,
                                     sizeof(char *))) {
                free(copy);
                st = fail_at(r, KDRT_ERR_OUT_OF_MEMORY, "out of memory");
            } else {
                memcpy(copy, name, len + 1);
                r->unknown_material_cap = cap;
                r->unknown_materials[r->unknown_material_count++] = copy;
            }
        }
    }
    if (name != small) free(name);
    return st;
}

static void read_group(obj_reader *r, char keyword, const char *p, const char *end)
{
    /* `g a b` puts the following faces in groups a and b; `o name` names one object. Names are
     * counted (scene->group_count), not kept: the scene has no use for them. */
    p = kdrt__skip_space(p, end);
    if (keyword == 'o') {
        if (p < end) r->scene->group_count++;
        return;
    }
    while (p < end) {
        r->scene->group_count++;
        p = kdrt__skip_space(p + kdrt__token_length(p, end), end);
    }
}

/* ---------------------------------------------------------------------------------------- */
/* Lines                                                                                     */
/* ---------------------------------------------------------------------------------------- */

static bool keyword_is(const char *kw, size_t n, const char *word)
{
    return strlen(word) == n && memcmp(kw, word, n) == 0;
}

static kdrt_status other_statement(obj_reader *r, const char *kw, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        unsigned char c = (unsigned char)kw[i];
        if (!(c == '_' || (c >= '0' && c <= '9') || ((c | 32) >= 'a' && (c | 32) <= 'z')))
            return fail_at(r, KDRT_ERR_PARSE, "not an OBJ statement (byte 0x%02x in keyword)", c);
    }
    for (size_t i = 0; i < SKIPPED_COUNT; i++) {
        if (!keyword_is(kw, n, skipped_keywords[i])) continue;
        if (!r->warned_skipped[i]) {
            r->warned_skipped[i] = true;
            warn_at(r, "'%s' statements are not supported; skipped", skipped_keywords[i]);
        }
        return KDRT_OK;
    }
    for (int i = 0; i < r->warned_unknown_count; i++)
        if (keyword_is(kw, n, r->warned_unknown[i])) return KDRT_OK;
    if (r->warned_unknown_count < 16 && n < sizeof r->warned_unknown[0]) {
        memcpy(r->warned_unknown[r->warned_unknown_count], kw, n);
        r->warned_unknown[r->warned_unknown_count++][n] = '\0';
    }
    warn_at(r, "unknown statement '%.*s'; skipped", clip40(n), kw);
    return KDRT_OK;
}

static kdrt_status statement(obj_reader *r, const char *line, const char *end)
{
    size_t n = kdrt__token_length(line, end);
    const char *p = line + n;
    if (n == 1) {
        switch (line[0]) {
        case 'v': return read_vertex(r, p, end);
        case 'f': return read_face(r, p, end);
        case 'g':
        case 'o': read_group(r, line[0], p, end); return KDRT_OK;
        case 's': return KDRT_OK; /* smoothing groups: shading normals come from vn only */
        default: break;
        }
    } else if (n == 2 && line[0] == 'v') {
        if (line[1] == 'n') return read_normal(r, p, end);
        if (line[1] == 't') return read_texcoord(r, p, end);
    } else if (n == 6) {
        if (memcmp(line, "usemtl", 6) == 0) return read_usemtl(r, p, end);
        if (memcmp(line, "mtllib", 6) == 0) return read_mtllib(r, p, end);
    }
    return other_statement(r, line, n);
}

static void drop_unreferenced(kdrt_scene *s)
{
    if (!s->tri_normal) {
        free(s->normals);
        s->normals = NULL;
        s->normal_count = s->normal_capacity = 0;
    }
    if (!s->tri_texcoord) {
        free(s->texcoords);
        s->texcoords = NULL;
        s->texcoord_count = s->texcoord_capacity = 0;
    }
}

static void reader_free(obj_reader *r)
{
    kdrt__text_close(&r->text);
    for (size_t i = 0; i < r->unknown_material_count; i++) free(r->unknown_materials[i]);
    free(r->unknown_materials);
    free(r->corners);
    free(r->xy);
    free(r->links);
    free(r->dir);
    free(r);
}

kdrt_status kdrt__obj_load_limited(const char *path, const kdrt_load_options *options, size_t max_line,
                                   kdrt_scene **out)
{
    *out = NULL;
    obj_reader *r = calloc(1, sizeof *r);
    if (!r) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory");
    r->path = path;
    r->options = options;
    r->material = KDRT_INVALID_ID;
    uint32_t flags = options ? options->flags : 0;
    r->ignore_normals = flags & KDRT_LOAD_IGNORE_NORMALS;
    r->ignore_texcoords = flags & KDRT_LOAD_IGNORE_TEXCOORDS;
    r->ignore_mtl = flags & KDRT_LOAD_IGNORE_MTL;
    const char *slash = strrchr(path, '/');
    size_t dlen = slash ? (size_t)(slash - path) + 1 : 0;
    r->dir = malloc(dlen + 1);
    if (!r->dir) {
        free(r);
        return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory");
    }
    memcpy(r->dir, path, dlen);
    r->dir[dlen] = '\0';

    kdrt_status st = kdrt__text_open(&r->text, path, max_line);
    if (st) {
        reader_free(r);
        return st;
    }
    if ((st = kdrt__scene_new(&r->scene))) {
        reader_free(r);
        return st;
    }
    for (;;) {
        const char *b, *e;
        if ((st = kdrt__text_next(&r->text, &b, &e)) || !b) break;
        if ((st = statement(r, b, e))) break;
    }
    kdrt_scene *scene = r->scene;
    reader_free(r);
    if (st) {
        kdrt__scene_free(scene);
        return st;
    }
    drop_unreferenced(scene);
    kdrt__scene_trim(scene);
    *out = scene;
    return KDRT_OK;
}

kdrt_status kdrt__obj_load(const char *path, const kdrt_load_options *options, kdrt_scene **out)
{
    return kdrt__obj_load_limited(path, options, 0, out);
}
