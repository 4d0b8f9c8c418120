/* cli.h - small helpers shared by the command-line tools (kdbuild, kdrender, kdview, kdrender-mpi): number parsing,
 * human-readable sizes, a terminal progress bar, JSON string output. Public header only. */
#ifndef KDRT_TOOLS_CLI_H
#define KDRT_TOOLS_CLI_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

/* Parse a whole decimal integer in [min, max]; false on junk, overflow or range. */
bool cli_parse_long(const char *s, long min, long max, long *out);
/* Parse a whole finite float in [min, max]; false otherwise. */
bool cli_parse_float(const char *s, float min, float max, float *out);

/* "x,y,z" -> exactly n comma-separated finite floats (each within +-1e30); false on junk. */
bool cli_parse_floats(const char *s, float *out, int n);

/* Case-insensitive suffix test ("scene.PNG" ends with ".png"). */
bool cli_ends_with(const char *s, const char *suffix);

/* "1.5 KiB", "12.3 MiB", "512 B": binary units, three significant digits. Returns buf. */
const char *cli_format_size(uint64_t bytes, char *buf, size_t size);

/* Monotonic seconds. */
double cli_now(void);

/* If arg is "--name=value" or "--name" followed by a value in argv[*i + 1], store the value and
 * advance *i as needed; returns 1 when matched with a value, 0 when not this option, -1 when the
 * option is given without its value. */
int cli_option_value(int argc, char **argv, int *i, const char *name, const char **value);

/* cli_option_value, also taking the short form `short_name VALUE` (e.g. "-o" FILE). */
int cli_option_value2(int argc, char **argv, int *i, const char *short_name, const char *name,
                      const char **value);

/* Argument a is not a known option: take it as the one input (*input, true), or report an unknown
 * option or a second input on err (NULL: silently) and return false (a usage error). */
bool cli_input_argument(FILE *err, const char *prog, const char *a, const char **input);

/* Report option a's missing value (missing) or bad value on err (NULL: silently); returns 1, the
 * tools' usage exit code. */
int cli_option_error(FILE *err, const char *prog, const char *a, const char *value, bool missing);

/* A one-line progress bar on stderr, drawn only when stderr is a terminal and not quiet.
 * Updates are rate-limited (about 10 per second) and may come from any one thread at a time. */
typedef struct cli_progress {
    bool enabled;
    double start, last_draw;
    int last_permille;
    const char *label;
} cli_progress;

void cli_progress_init(cli_progress *p, const char *label, bool quiet);
void cli_progress_update(cli_progress *p, double fraction);
/* Erase the bar (call before printing anything else). */
void cli_progress_done(cli_progress *p);

/* Write s as a JSON string literal (quotes and escapes included). */
void cli_json_string(FILE *f, const char *s);

#endif
