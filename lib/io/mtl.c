/* mtl.c - Wavefront MTL reader: newmtl blocks of Phong parameters, mapped onto kdrt_material. */
#include "io/mtl.h"

#include "io/text.h"

#include <stdlib.h>
#include <string.h>

typedef struct mtl_reader {
    kdrt__text text;
    const kdrt_load_options *options;
    kdrt_scene *scene;
    kdrt_material current;
    char *name;               /* of the material being read, or NULL before the first newmtl */
    bool has_dissolve, has_filter;
    bool warned_maps;
    char warned_unknown[16][24]; /* unknown keywords already reported */
    int warned_unknown_count;
} mtl_reader;

static float max3(const float v[3])
{
    float m = v[0] > v[1] ? v[0] : v[1];
    return m > v[2] ? m : v[2];
}

void kdrt__mtl_apply_illum(kdrt_material *m, bool has_dissolve, bool has_filter)
{
    /* The literal reading of the table on kdrt_material: each model forces only what it says;
     * everything else keeps what the MTL statements gave. */
    bool transparent = false;
    switch (m->illum) {
    case 0:
        m->reflectivity = 0.0f;
        m->transparency = 0.0f;
        for (int k = 0; k < 3; k++) m->specular[k] = 0.0f;
        break;
    case 1:
        for (int k = 0; k < 3; k++) m->specular[k] = 0.0f;
        break;
    case 2:
        break;
    case 3:
    case 5:
    case 8:
        m->reflectivity = max3(m->specular);
        break;
    case 4:
    case 9:
        m->reflectivity = max3(m->specular);
        m->ior = 1.0f;
        transparent = true;
        break;
    case 6:
    case 7:
        m->reflectivity = max3(m->specular);
        transparent = true;
        break;
    default:
        break;
    }
    if (transparent && !has_dissolve) m->transparency = has_filter ? max3(m->transmission_filter) : 1.0f;
}

static size_t clip40(size_t n) { return n > 40 ? 40 : n; }

static kdrt_status bad(mtl_reader *r, const char *what, const char *p, const char *end)
{
    int n = (int)kdrt__token_length(p, end);
    if (n > 40) n = 40;
    if (n == 0)
        return kdrt__fail(KDRT_ERR_PARSE, "%s:%llu: %s: missing number", r->text.path,
                          (unsigned long long)r->text.line, what);
    return kdrt__fail(KDRT_ERR_PARSE, "%s:%llu: %s: bad number '%.*s'", r->text.path,
                      (unsigned long long)r->text.line, what, n, p);
}

static kdrt_status number(mtl_reader *r, const char *what, const char **p, const char *end, float *v)
{
    *p = kdrt__skip_space(*p, end);
    const char *at = *p;
    bool non_finite;
    if (kdrt__parse_float(p, end, v, &non_finite)) return KDRT_OK;
    if (non_finite)
        return kdrt__fail(KDRT_ERR_PARSE, "%s:%llu: %s: non-finite value", r->text.path,
                          (unsigned long long)r->text.line, what);
    return bad(r, what, at, end);
}

static kdrt_status trailing(mtl_reader *r, const char *what, const char *p, const char *end)
{
    p = kdrt__skip_space(p, end);
    if (p == end) return KDRT_OK;
    return kdrt__fail(KDRT_ERR_PARSE, "%s:%llu: %s: unexpected '%.*s'", r->text.path,
                      (unsigned long long)r->text.line, what, (int)clip40(kdrt__token_length(p, end)), p);
}

/* "K? r [g b]" (g and b default to r, as the MTL format says); "K? spectral file" and
 * "K? xyz x y z" are CIE/spectral forms we do not model: warning, statement ignored. */
static kdrt_status colour(mtl_reader *r, const char *what, const char *p, const char *end, float out[3],
                          bool *set)
{
    p = kdrt__skip_space(p, end);
    size_t n = kdrt__token_length(p, end);
    if ((n == 8 && strncmp(p, "spectral", 8) == 0) || (n == 3 && strncmp(p, "xyz", 3) == 0)) {
        kdrt__warn(r->options, &r->scene->warning_count, "%s:%llu: %s %.*s is not supported; ignored",
                   r->text.path, (unsigned long long)r->text.line, what, (int)n, p);
        return KDRT_OK;
    }
    float c[3];
    kdrt_status st = number(r, what, &p, end, &c[0]);
    if (st) return st;
    p = kdrt__skip_space(p, end);
    if (p == end) {
        c[1] = c[2] = c[0];
    } else {
        if ((st = number(r, what, &p, end, &c[1])) || (st = number(r, what, &p, end, &c[2]))) return st;
        if ((st = trailing(r, what, p, end))) return st;
    }
    memcpy(out, c, sizeof c);
    if (set) *set = true;
    return KDRT_OK;
}

static kdrt_status scalar(mtl_reader *r, const char *what, const char *p, const char *end, float *out)
{
    float v;
    kdrt_status st = number(r, what, &p, end, &v);
    if (st || (st = trailing(r, what, p, end))) return st;
    *out = v;
    return KDRT_OK;
}

/* Store the material read so far, replacing an earlier one of the same name: MTL files are
 * often concatenated or overridden, and the last word is the one the author saw. */
static kdrt_status finish(mtl_reader *r)
{
    if (!r->name) return KDRT_OK;
    kdrt__mtl_apply_illum(&r->current, r->has_dissolve, r->has_filter);
    uint32_t idx = kdrt__scene_find_material(r->scene, r->name);
    kdrt_status st = KDRT_OK;
    if (idx != KDRT_INVALID_ID) {
        kdrt__warn(r->options, &r->scene->warning_count,
                   "%s:%llu: material '%s' defined again; the later definition replaces the earlier",
                   r->text.path, (unsigned long long)r->text.line, r->name);
        r->scene->materials[idx] = r->current;
    } else {
        st = kdrt__scene_push_material(r->scene, &r->current, r->name, NULL);
    }
    free(r->name);
    r->name = NULL;
    return st;
}

static bool keyword_is(const char *kw, size_t n, const char *word)
{
    return strlen(word) == n && memcmp(kw, word, n) == 0;
}

static void warn_unknown(mtl_reader *r, const char *kw, size_t n)
{
    for (int i = 0; i < r->warned_unknown_count; i++)
        if (keyword_is(kw, n, r->warned_unknown[i])) return;
    if (r->warned_unknown_count < 16 && n < sizeof r->warned_unknown[0]) {
        memcpy(r->warned_unknown[r->warned_unknown_count], kw, n);
        r->warned_unknown[r->warned_unknown_count++][n] = '\0';
    }
    kdrt__warn(r->options, &r->scene->warning_count, "%s:%llu: unknown MTL statement '%.*s'; ignored",
               r->text.path, (unsigned long long)r->text.line, (int)(n > 40 ? 40 : n), kw);
}

/* "Ka 0.63 0.065 0.05 # Red": a '#' that starts a word ends the statement. */
static const char *strip_comment(const char *p, const char *end)
{
    for (const char *q = p; q < end; q++) {
        if (*q == '#' && q > p && kdrt__is_space(q[-1])) {
            end = q;
            break;
        }
    }
    while (end > p && kdrt__is_space(end[-1])) end--;
    return end;
}

static kdrt_status statement(mtl_reader *r, const char *line, const char *end)
{
    size_t n = kdrt__token_length(line, end);
    const char *kw = line;
    const char *p = line + n;
    for (size_t i = 0; i < n; i++) {
        unsigned char c = (unsigned char)kw[i];
        if (!(c == '_' || c == '-' || (c >= '0' && c <= '9') || ((c | 32) >= 'a' && (c | 32) <= 'z')))
            return kdrt__fail(KDRT_ERR_PARSE, "%s:%llu: not an MTL statement (byte 0x%02x)", r->text.path,
                              (unsigned long long)r->text.line, c);
    }
    if (keyword_is(kw, n, "newmtl")) {
        kdrt_status st = finish(r);
        if (st) return st;
        const char *name = kdrt__skip_space(p, end);
        if (name == end)
            return kdrt__fail(KDRT_ERR_PARSE, "%s:%llu: newmtl without a name", r->text.path,
                              (unsigned long long)r->text.line);
        size_t len = (size_t)(end - name);
        r->name = malloc(len + 1);
        if (!r->name) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory");
        memcpy(r->name, name, len);
        r->name[len] = '\0';
        kdrt_material_init(&r->current);
        r->has_dissolve = r->has_filter = false;
        return KDRT_OK;
    }
    end = strip_comment(p, end);
    bool is_map = (n > 4 && memcmp(kw, "map_", 4) == 0) || keyword_is(kw, n, "bump") ||
                  keyword_is(kw, n, "disp") || keyword_is(kw, n, "decal") || keyword_is(kw, n, "refl") ||
                  keyword_is(kw, n, "norm");
    if (is_map) {
        if (!r->warned_maps) {
            r->warned_maps = true;
            kdrt__warn(r->options, &r->scene->warning_count,
                       "%s:%llu: texture maps (%.*s) are not supported; ignored", r->text.path,
                       (unsigned long long)r->text.line, (int)(n > 40 ? 40 : n), kw);
        }
        return KDRT_OK;
    }
    static const char *const known[] = {"Ka", "Kd", "Ks", "Ke", "Tf", "Ns", "Ni", "d", "Tr", "illum"};
    bool is_known = false;
    for (size_t i = 0; i < sizeof known / sizeof known[0]; i++) is_known |= keyword_is(kw, n, known[i]);
    if (!is_known) {
        warn_unknown(r, kw, n);
        return KDRT_OK;
    }
    if (!r->name) {
        kdrt__warn(r->options, &r->scene->warning_count, "%s:%llu: '%.*s' before any newmtl; ignored",
                   r->text.path, (unsigned long long)r->text.line, (int)n, kw);
        return KDRT_OK;
    }
    kdrt_material *m = &r->current;
    char what[8];
    memcpy(what, kw, n);
    what[n] = '\0';
    if (keyword_is(kw, n, "Ka")) return colour(r, what, p, end, m->ambient, NULL);
    if (keyword_is(kw, n, "Kd")) return colour(r, what, p, end, m->diffuse, NULL);
    if (keyword_is(kw, n, "Ks")) return colour(r, what, p, end, m->specular, NULL);
    if (keyword_is(kw, n, "Ke")) return colour(r, what, p, end, m->emission, NULL);
    if (keyword_is(kw, n, "Tf")) return colour(r, what, p, end, m->transmission_filter, &r->has_filter);
    if (keyword_is(kw, n, "Ns")) return scalar(r, what, p, end, &m->shininess);
    if (keyword_is(kw, n, "Ni")) return scalar(r, what, p, end, &m->ior);
    if (keyword_is(kw, n, "d")) {
        p = kdrt__skip_space(p, end);
        if (end - p >= 5 && memcmp(p, "-halo", 5) == 0 && (end - p == 5 || kdrt__is_space(p[5]))) p += 5;
        float d;
        kdrt_status st = scalar(r, what, p, end, &d);
        if (st) return st;
        m->transparency = 1.0f - d;
        r->has_dissolve = true;
        return KDRT_OK;
    }
    if (keyword_is(kw, n, "Tr")) {
        kdrt_status st = scalar(r, what, p, end, &m->transparency);
        if (!st) r->has_dissolve = true;
        return st;
    }
    /* illum */
    p = kdrt__skip_space(p, end);
    const char *at = p;
    int64_t model;
    if (!kdrt__parse_int(&p, end, &model)) return bad(r, "illum", at, end);
    kdrt_status st = trailing(r, "illum", p, end);
    if (st) return st;
    if (model < 0 || model > 10) {
        kdrt__warn(r->options, &r->scene->warning_count,
                   "%s:%llu: illum %lld is not a model 0..10; using 2", r->text.path,
                   (unsigned long long)r->text.line, (long long)model);
        model = 2;
    }
    m->illum = (int32_t)model;
    return KDRT_OK;
}

kdrt_status kdrt__mtl_load(const char *path, const kdrt_load_options *options, kdrt_scene *scene,
                           bool *missing)
{
    *missing = false;
    mtl_reader *r = calloc(1, sizeof *r);
    if (!r) return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "out of memory");
    r->options = options;
    r->scene = scene;
    kdrt_status st = kdrt__text_open(&r->text, path, 0);
    if (st == KDRT_ERR_IO) {
        *missing = true;
        free(r);
        return KDRT_OK;
    }
    if (st) {
        free(r);
        return st;
    }
    for (;;) {
        const char *b, *e;
        if ((st = kdrt__text_next(&r->text, &b, &e)) || !b) break;
        if ((st = statement(r, b, e))) break;
    }
    if (!st) st = finish(r);
    free(r->name);
    kdrt__text_close(&r->text);
    free(r);
    return st;
}
