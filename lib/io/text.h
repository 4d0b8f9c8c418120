/* text.h - streamed line reading and number parsing for the text scene formats (OBJ, MTL).
 *
 * The reader hands out one logical line at a time as a [begin, end) range inside its own buffer,
 * so the parsers work in place without a malloc per line. It reads plain or gzip files (detected
 * by the magic bytes 1f 8b, not the suffix) in 1 MiB chunks, joins `\` continuation lines,
 * strips CR, leading and trailing white space and a UTF-8 byte order mark, and skips blank and
 * comment (`#`) lines, including comment lines longer than the buffer, without keeping them. */
#ifndef KDRT_IO_TEXT_H
#define KDRT_IO_TEXT_H

#include "core/core.h"

/* Lines longer than this (after joining continuations) fail with KDRT_ERR_LIMIT. A face with a
 * million corners "f 1234567/1234567/1234567 ..." is about 25 MB, well inside it. */
#define KDRT__TEXT_MAX_LINE ((size_t)256 << 20)
/* Read size; overridable at compile time so the fuzz build (scripts/fuzz.sh) can use a small one
 * that makes its short inputs cross chunk boundaries and skips a 1 MiB malloc per input. */
#ifndef KDRT__TEXT_CHUNK
#define KDRT__TEXT_CHUNK ((size_t)1 << 20)
#endif

typedef struct kdrt__text {
    const char *path;         /* for messages; borrowed */
    int fd;                   /* plain file, or -1 */
    void *gz;                 /* gzFile, or NULL */
    char *buf;
    size_t cap;               /* bytes allocated in buf */
    size_t len;               /* bytes of data in buf */
    size_t pos;               /* start of the first line not yet handed out */
    size_t max_line;
    uint64_t line;            /* number of the first physical line of the current logical line */
    uint64_t next_line;       /* number of the next physical line to start */
    bool eof;
    bool bom_checked;
} kdrt__text;

/* Open path for reading. Errors: KDRT_ERR_IO "path: strerror" (also for a directory),
 * KDRT_ERR_OUT_OF_MEMORY. max_line 0 means KDRT__TEXT_MAX_LINE. On failure t needs no close. */
kdrt_status kdrt__text_open(kdrt__text *t, const char *path, size_t max_line);

/* Next non-blank, non-comment logical line, trimmed of white space: *begin .. *end (never
 * empty). At the end of the file *begin = *end = NULL and KDRT_OK is returned. The range stays
 * valid until the next call. t->line is its line number. Errors: KDRT_ERR_IO, KDRT_ERR_LIMIT,
 * KDRT_ERR_OUT_OF_MEMORY. */
kdrt_status kdrt__text_next(kdrt__text *t, const char **begin, const char **end);

void kdrt__text_close(kdrt__text *t);

static inline bool kdrt__is_space(char c)
{
    return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f';
}

static inline const char *kdrt__skip_space(const char *p, const char *end)
{
    while (p < end && kdrt__is_space(*p)) p++;
    return p;
}

/* Parse a decimal floating-point number at *p (before end): optional sign, digits with an
 * optional '.', optional exponent. On success *p moves past it and true is returned. No white
 * space is skipped, and the number must be followed by end, white space or '/' (so "1.5x" is
 * rejected). Infinity and NaN spellings are rejected here; *non_finite is set to true when the
 * text spells one or overflows a float, so the caller can say "non-finite". */
bool kdrt__parse_float(const char **p, const char *end, float *value, bool *non_finite);

/* Parse an optionally signed decimal integer at *p with overflow checks; same termination rule
 * as kdrt__parse_float. Values outside [-2^62, 2^62] fail (no valid OBJ index is that large). */
bool kdrt__parse_int(const char **p, const char *end, int64_t *value);

/* Length of the token at p (up to white space or end). */
static inline size_t kdrt__token_length(const char *p, const char *end)
{
    const char *q = p;
    while (q < end && !kdrt__is_space(*q)) q++;
    return (size_t)(q - p);
}

/* Report a warning "fmt..." through o->warning (when set) and count it in *count. */
void kdrt__warn(const kdrt_load_options *o, uint32_t *count, const char *fmt, ...) KDRT__PRINTF(3, 4);

#endif
