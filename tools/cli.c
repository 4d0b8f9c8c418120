/* cli.c - helpers shared by the command-line tools; see cli.h. */
#define _POSIX_C_SOURCE 200809L
#include "cli.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <time.h>
#include <unistd.h>

bool cli_parse_long(const char *s, long min, long max, long *out)
{
    if (!s || !*s) return false;
    char *end;
    errno = 0;
    long v = strtol(s, &end, 10);
    if (errno || *end || v < min || v > max) return false;
    *out = v;
    return true;
}

bool cli_parse_float(const char *s, float min, float max, float *out)
{
    if (!s || !*s) return false;
    char *end;
    errno = 0;
    double v = strtod(s, &end);
    if (errno || *end || !isfinite(v) || v < min || v > max) return false;
    *out = (float)v;
    return true;
}

bool cli_parse_floats(const char *s, float *out, int n)
{
    char buf[256];
    if (strlen(s) >= sizeof buf) return false;
    strcpy(buf, s);
    char *save = NULL, *tok = strtok_r(buf, ",", &save);
    for (int i = 0; i < n; i++) {
        if (!tok || !cli_parse_float(tok, -1e30f, 1e30f, &out[i])) return false;
        tok = strtok_r(NULL, ",", &save);
    }
    return tok == NULL;
}

bool cli_ends_with(const char *s, const char *suffix)
{
    size_t a = strlen(s), b = strlen(suffix);
    return a >= b && !strcasecmp(s + a - b, suffix);
}

const char *cli_format_size(uint64_t bytes, char *buf, size_t size)
{
    static const char *units[] = {"B", "KiB", "MiB", "GiB", "TiB", "PiB"};
    double v = (double)bytes;
    int u = 0;
    while (v >= 1024.0 && u < 5) {
        v /= 1024.0;
        u++;
    }
    if (u == 0) snprintf(buf, size, "%llu B", (unsigned long long)bytes);
    else snprintf(buf, size, v < 10 ? "%.2f %s" : v < 100 ? "%.1f %s" : "%.0f %s", v, units[u]);
    return buf;
}

double cli_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int cli_option_value(int argc, char **argv, int *i, const char *name, const char **value)
{
    const char *a = argv[*i];
    size_t n = strlen(name);
    if (strncmp(a, name, n) != 0) return 0;
    if (a[n] == '=') {
        *value = a + n + 1;
        return 1;
    }
    if (a[n] != '\0') return 0;
    if (*i + 1 >= argc) return -1;
    *value = argv[++*i];
    return 1;
}

void cli_progress_init(cli_progress *p, const char *label, bool quiet)
{
    memset(p, 0, sizeof *p);
    p->enabled = !quiet && isatty(STDERR_FILENO);
    p->label = label;
    p->start = cli_now();
    p->last_permille = -1;
}

void cli_progress_update(cli_progress *p, double fraction)
{
    if (!p->enabled) return;
    if (!(fraction >= 0)) fraction = 0;
    if (fraction > 1) fraction = 1;
    double now = cli_now();
    int permille = (int)(fraction * 1000);
    if (permille == p->last_permille || (now - p->last_draw < 0.1 && permille < 1000)) return;
    p->last_permille = permille;
    p->last_draw = now;
    enum { WIDTH = 40 };
    char bar[WIDTH + 1];
    int filled = (int)(fraction * WIDTH);
    for (int i = 0; i < WIDTH; i++) bar[i] = i < filled ? '#' : '.';
    bar[WIDTH] = '\0';
    fprintf(stderr, "\r%s [%s] %5.1f%% %6.1fs", p->label, bar, 100 * fraction, now - p->start);
    fflush(stderr);
}

void cli_progress_done(cli_progress *p)
{
    if (!p->enabled || p->last_permille < 0) return;
    fprintf(stderr, "\r\033[K");
    fflush(stderr);
    p->last_permille = -1;
}

void cli_json_string(FILE *f, const char *s)
{
    fputc('"', f);
    for (const unsigned char *c = (const unsigned char *)s; *c; c++) {
        if (*c == '"' || *c == '\\') fprintf(f, "\\%c", *c);
        else if (*c < 0x20) fprintf(f, "\\u%04x", *c);
        else fputc(*c, f);
    }
    fputc('"', f);
}

int cli_option_value2(int argc, char **argv, int *i, const char *short_name, const char *name,
                      const char **value)
{
    if (strcmp(argv[*i], short_name) != 0) return cli_option_value(argc, argv, i, name, value);
    if (*i + 1 >= argc) return -1;
    *value = argv[++*i];
    return 1;
}

bool cli_input_argument(FILE *err, const char *prog, const char *a, const char **input)
{
    if (a[0] == '-' && a[1] != '\0') {
        if (err) fprintf(err, "%s: unknown option '%s' (see %s --help)\n", prog, a, prog);
        return false;
    }
    if (*input) {
        if (err) fprintf(err, "%s: more than one input ('%s' and '%s')\n", prog, *input, a);
        return false;
    }
    *input = a;
    return true;
}

int cli_option_error(FILE *err, const char *prog, const char *a, const char *value, bool missing)
{
    if (!err) return 1;
    if (missing) fprintf(err, "%s: option '%s' needs a value\n", prog, a);
    else fprintf(err, "%s: bad value '%s' for %s (see %s --help)\n", prog, value ? value : "", a, prog);
    return 1;
}
