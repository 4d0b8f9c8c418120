/* text.c - streamed line reader (plain or gzip) and locale-independent number parsing. */
#include "io/text.h"

#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

/* ---------------------------------------------------------------------------------------- */
/* Line reader                                                                               */
/* ---------------------------------------------------------------------------------------- */

static kdrt_status read_more(kdrt__text *t)
{
    size_t room = t->cap - t->len;
    if (room > (size_t)INT_MAX) room = (size_t)INT_MAX;
    if (t->gz) {
        int n = gzread((gzFile)t->gz, t->buf + t->len, (unsigned)room);
        if (n < 0) {
            int code = 0;
            const char *msg = gzerror((gzFile)t->gz, &code);
            if (code == Z_ERRNO)
                return kdrt__fail(KDRT_ERR_IO, "%s: %s", t->path, strerror(errno));
            return kdrt__fail(KDRT_ERR_IO, "%s: corrupt gzip data: %s", t->path, msg);
        }
        if (n == 0) {
            /* gzread reports a truncated stream as a short read plus an error state. */
            int code = 0;
            const char *msg = gzerror((gzFile)t->gz, &code);
            if (code != Z_OK && code != Z_STREAM_END)
                return kdrt__fail(KDRT_ERR_IO, "%s: corrupt gzip data: %s", t->path, msg);
            t->eof = true;
        }
        t->len += (size_t)n;
        return KDRT_OK;
    }
    for (;;) {
        ssize_t n = read(t->fd, t->buf + t->len, room);
        if (n < 0 && errno == EINTR) continue;
        if (n < 0) return kdrt__fail(KDRT_ERR_IO, "%s: %s", t->path, strerror(errno));
        if (n == 0) t->eof = true;
        t->len += (size_t)n;
        return KDRT_OK;
    }
}

kdrt_status kdrt__text_open(kdrt__text *t, const char *path, size_t max_line)
{
    memset(t, 0, sizeof *t);
    t->fd = -1;
    t->path = path;
    t->max_line = max_line ? max_line : KDRT__TEXT_MAX_LINE;
    t->next_line = 1;
    int fd = open(path, O_RDONLY);
    if (fd < 0) return kdrt__fail(KDRT_ERR_IO, "%s: %s", path, strerror(errno));
    struct stat sb;
    if (fstat(fd, &sb) != 0) {
        int e = errno;
        close(fd);
        return kdrt__fail(KDRT_ERR_IO, "%s: %s", path, strerror(e));
    }
    if (S_ISDIR(sb.st_mode)) {
        close(fd);
        return kdrt__fail(KDRT_ERR_IO, "%s: %s", path, strerror(EISDIR));
    }
    unsigned char magic[2];
    ssize_t got;
    do got = pread(fd, magic, 2, 0);
    while (got < 0 && errno == EINTR);
    /* A pipe or FIFO cannot be peeked at: it is read as plain text (gzip is refused below). */
    const bool stream = got < 0 && errno == ESPIPE;
    if (got < 0 && !stream) {
        int e = errno;
        close(fd);
        return kdrt__fail(KDRT_ERR_IO, "%s: %s", path, strerror(e));
    }
    if (got == 2 && magic[0] == 0x1f && magic[1] == 0x8b) {
        gzFile gz = gzdopen(fd, "rb");
        if (!gz) {
            close(fd);
            return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "%s: out of memory opening gzip stream", path);
        }
        gzbuffer(gz, 256u << 10);
        t->gz = gz;
    } else {
        t->fd = fd;
    }
    t->cap = KDRT__TEXT_CHUNK;
    t->buf = malloc(t->cap);
    if (!t->buf) {
        kdrt__text_close(t);
        return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "%s: out of memory", path);
    }
    /* A UTF-8 byte order mark may open the file; it is not part of the first line. */
    kdrt_status st = KDRT_OK;
    while (!st && t->len < 3 && !t->eof) st = read_more(t);
    if (st) {
        kdrt__text_close(t);
        return st;
    }
    if (stream && t->len >= 2 && (unsigned char)t->buf[0] == 0x1f && (unsigned char)t->buf[1] == 0x8b) {
        kdrt__text_close(t);
        return kdrt__fail(KDRT_ERR_IO, "%s: gzip data from a pipe is not supported; decompress it first", path);
    }
    if (t->len >= 3 && memcmp(t->buf, "\xEF\xBB\xBF", 3) == 0) t->pos = 3;
    return KDRT_OK;
}

void kdrt__text_close(kdrt__text *t)
{
    if (t->gz) gzclose((gzFile)t->gz);
    if (t->fd >= 0) close(t->fd);
    free(t->buf);
    t->gz = NULL;
    t->fd = -1;
    t->buf = NULL;
}

/* True when the bytes of a line seen so far show it is a comment. */
static bool starts_comment(const char *p, const char *end)
{
    p = kdrt__skip_space(p, end);
    return p < end && *p == '#';
}

/* Make room for at least one more chunk after the data kept from pos on. */
static kdrt_status make_room(kdrt__text *t, size_t *scan)
{
    size_t keep = t->len - t->pos;
    if (t->pos) {
        memmove(t->buf, t->buf + t->pos, keep);
        *scan -= t->pos;
        t->pos = 0;
        t->len = keep;
    }
    if (keep > t->max_line)
        return kdrt__fail(KDRT_ERR_LIMIT, "%s:%llu: line longer than %zu bytes", t->path,
                          (unsigned long long)t->line, t->max_line);
    if (t->cap - t->len >= KDRT__TEXT_CHUNK / 2) return KDRT_OK;
    /* Double, but never past what the longest allowed line needs. */
    size_t limit = t->max_line + 2 * KDRT__TEXT_CHUNK;
    size_t cap = t->cap * 2 > t->len + KDRT__TEXT_CHUNK ? t->cap * 2 : t->len + KDRT__TEXT_CHUNK;
    if (cap > limit) cap = limit > t->len + KDRT__TEXT_CHUNK ? limit : t->len + KDRT__TEXT_CHUNK;
    char *b = realloc(t->buf, cap);
    if (!b)
        return kdrt__fail(KDRT_ERR_OUT_OF_MEMORY, "%s:%llu: out of memory buffering a %zu-byte line",
                          t->path, (unsigned long long)t->line, keep);
    t->buf = b;
    t->cap = cap;
    return KDRT_OK;
}

kdrt_status kdrt__text_next(kdrt__text *t, const char **begin, const char **end)
{
    *begin = *end = NULL;
    size_t scan = t->pos;      /* where the search for the line's '\n' resumes */
    bool in_comment = false;   /* dropping a comment line that did not fit in the buffer */
    t->line = t->next_line;
    for (;;) {
        char *base = t->buf;
        char *nl = scan < t->len ? memchr(base + scan, '\n', t->len - scan) : NULL;
        if (!nl && !t->eof) {
            kdrt_status st;
            if (in_comment || starts_comment(base + t->pos, base + t->len)) {
                /* Comment text is never kept, so a comment of any length costs no memory. */
                in_comment = true;
                t->pos = t->len = scan = 0;
            } else if ((st = make_room(t, &scan))) {
                return st;
            }
            if ((st = read_more(t))) return st;
            continue;
        }
        if (!nl && t->pos == t->len) return KDRT_OK; /* end of file */
        size_t line_end = nl ? (size_t)(nl - base) : t->len;
        size_t next = nl ? line_end + 1 : t->len;
        if (in_comment || starts_comment(base + t->pos, base + line_end)) {
            /* A comment ends at its newline: a trailing '\' does not continue it. */
            in_comment = false;
            t->pos = scan = next;
            t->line = ++t->next_line;
            continue;
        }
        size_t e = line_end;
        while (e > scan && base[e - 1] == '\r') e--;
        if (e > scan && base[e - 1] == '\\') {
            /* Continuation: join with the next physical line, the break becoming white space. */
            for (size_t i = e - 1; i < next; i++) base[i] = ' ';
            t->next_line++;
            if (nl) {
                scan = next;
                continue;
            }
        }
        if (line_end - t->pos > t->max_line)
            return kdrt__fail(KDRT_ERR_LIMIT, "%s:%llu: line longer than %zu bytes", t->path,
                              (unsigned long long)t->line, t->max_line);
        const char *b = kdrt__skip_space(base + t->pos, base + line_end);
        const char *z = base + line_end;
        while (z > b && kdrt__is_space(z[-1])) z--;
        t->pos = scan = next;
        t->next_line++;
        if (b == z) {
            t->line = t->next_line;
            continue;
        }
        *begin = b;
        *end = z;
        return KDRT_OK;
    }
}

/* ---------------------------------------------------------------------------------------- */
/* Numbers                                                                                   */
/* ---------------------------------------------------------------------------------------- */

static inline bool is_digit(char c) { return (unsigned char)(c - '0') < 10; }

static inline bool at_terminator(const char *p, const char *end)
{
    return p == end || kdrt__is_space(*p) || *p == '/';
}

static bool spells_non_finite(const char *p, const char *end)
{
    static const char *const words[] = {"inf", "infinity", "nan"};
    size_t n = kdrt__token_length(p, end);
    for (size_t w = 0; w < 3; w++) {
        size_t k = strlen(words[w]);
        if (n >= k && strncasecmp(p, words[w], k) == 0 && (n == k || w == 2)) return true;
    }
    return false;
}

/* Exact powers of ten: 10^10 = 2^10 * 5^10 with 5^10 < 2^24 is the largest exact in a float,
 * 10^22 (5^22 < 2^53) the largest in a double. A mantissa that fits the format's significand
 * times or divided by an exact power is then one correctly rounded operation (Clinger 1990,
 * "How to read floating point numbers accurately", the fast path). */
static const float pow10_float[11] = {1e0f, 1e1f, 1e2f, 1e3f, 1e4f, 1e5f, 1e6f, 1e7f, 1e8f, 1e9f, 1e10f};
static const double pow10_double[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                        1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                        1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

#define KDRT__EXP_CLAMP 100000
#define KDRT__SLOW_DIGITS 780 /* > 767, the most significant digits a double can need */

/* The rare slow path: rewrite the number as "<digits>e<exp>" (no decimal point, so strtof's
 * locale does not matter) and let strtof round it to float. Beyond KDRT__SLOW_DIGITS digits the tail
 * only matters as "non-zero or not", kept as a sticky final 1. */
static float slow_decimal(const char *s, const char *stop, int explicit_exp)
{
    char text[KDRT__SLOW_DIGITS + 24];
    size_t n = 0;
    long exp10 = explicit_exp;
    bool in_fraction = false, sticky = false;
    for (const char *p = s; p < stop; p++) {
        if (*p == '.') {
            in_fraction = true;
            continue;
        }
        if (!is_digit(*p)) break;
        if (in_fraction) exp10--;
        if (n == 0 && *p == '0') continue;
        if (n < KDRT__SLOW_DIGITS) {
            text[n++] = *p;
        } else {
            exp10++;
            if (*p != '0') sticky = true;
        }
    }
    if (n == 0) return 0.0f;
    if (sticky) {
        text[n++] = '1';
        exp10--;
    }
    if (exp10 > 2 * KDRT__EXP_CLAMP) exp10 = 2 * KDRT__EXP_CLAMP;
    if (exp10 < -2 * KDRT__EXP_CLAMP) exp10 = -2 * KDRT__EXP_CLAMP;
    snprintf(text + n, sizeof text - n, "e%ld", exp10);
    return strtof(text, NULL);
}

bool kdrt__parse_float(const char **pp, const char *end, float *value, bool *non_finite)
{
    const char *p = *pp;
    *non_finite = false;
    bool neg = false;
    if (p < end && (*p == '-' || *p == '+')) neg = *p++ == '-';
    const char *mant_start = p;
    uint64_t mant = 0;
    int digits = 0, exp10 = 0;
    bool any = false, truncated = false;
    while (p < end && is_digit(*p)) {
        unsigned d = (unsigned)(*p++ - '0');
        any = true;
        if (digits < 19) {
            mant = mant * 10 + d;
            if (mant) digits++;
        } else {
            exp10++;
            truncated |= d != 0;
        }
    }
    if (p < end && *p == '.') {
        p++;
        while (p < end && is_digit(*p)) {
            unsigned d = (unsigned)(*p++ - '0');
            any = true;
            if (digits < 19) {
                mant = mant * 10 + d;
                if (mant) digits++;
                exp10--;
            } else {
                truncated |= d != 0;
            }
        }
    }
    if (!any) {
        if (spells_non_finite(mant_start, end)) *non_finite = true;
        return false;
    }
    const char *mant_stop = p;
    int explicit_exp = 0;
    if (p < end && (*p == 'e' || *p == 'E')) {
        p++;
        bool eneg = false;
        if (p < end && (*p == '-' || *p == '+')) eneg = *p++ == '-';
        if (p >= end || !is_digit(*p)) return false;
        while (p < end && is_digit(*p)) {
            if (explicit_exp < KDRT__EXP_CLAMP) explicit_exp = explicit_exp * 10 + (*p - '0');
            p++;
        }
        if (eneg) explicit_exp = -explicit_exp;
    }
    if (!at_terminator(p, end)) return false;
    float f;
    int e = exp10 + explicit_exp;
    if (mant == 0) {
        f = 0.0f;
    } else if (!truncated && mant < ((uint64_t)1 << 24) && e >= -10 && e <= 10) {
        f = (float)mant;
        f = e < 0 ? f / pow10_float[-e] : f * pow10_float[e];
    } else if (!truncated && mant < ((uint64_t)1 << 53) && e >= -22 && e <= 22) {
        /* Correctly rounded double, then float. Rounding twice errs only when the double lands
         * exactly on a midpoint between two floats (the 29 bits float drops are 1000...0), or
         * in the float subnormal range where more bits drop: those go the slow way. */
        double d = (double)mant;
        d = e < 0 ? d / pow10_double[-e] : d * pow10_double[e];
        uint64_t bits;
        memcpy(&bits, &d, sizeof bits);
        if ((bits & 0x1fffffffu) == 0x10000000u || d < 1.1754943508222875e-38)
            f = slow_decimal(mant_start, mant_stop, explicit_exp);
        else
            f = (float)d;
    } else {
        f = slow_decimal(mant_start, mant_stop, explicit_exp);
    }
    if (neg) f = -f;
    if (!isfinite(f)) {
        *non_finite = true;
        return false;
    }
    *value = f;
    *pp = p;
    return true;
}

bool kdrt__parse_int(const char **pp, const char *end, int64_t *value)
{
    const char *p = *pp;
    bool neg = false;
    if (p < end && (*p == '-' || *p == '+')) neg = *p++ == '-';
    if (p >= end || !is_digit(*p)) return false;
    int64_t v = 0;
    const int64_t limit = (int64_t)1 << 62;
    while (p < end && is_digit(*p)) {
        int d = *p++ - '0';
        if (v > (limit - d) / 10) return false;
        v = v * 10 + d;
    }
    if (!at_terminator(p, end)) return false;
    *value = neg ? -v : v;
    *pp = p;
    return true;
}

/* ---------------------------------------------------------------------------------------- */
/* Warnings                                                                                  */
/* ---------------------------------------------------------------------------------------- */

void kdrt__warn(const kdrt_load_options *o, uint32_t *count, const char *fmt, ...)
{
    if (*count < UINT32_MAX) (*count)++;
    if (!o || !o->warning) return;
    char msg[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    o->warning(o->warning_user, msg);
}
