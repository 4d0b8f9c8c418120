/* view_opts.h - the scene, camera and render flags that kdrender, kdview and kdrender-mpi share:
 * one parser and one --help fragment per flag, and the code that applies them (materials and
 * lights to the scene, the start camera), so the three tools set up a frame identically (kdrender
 * and kdrender-mpi must give bit-identical images for the same flags). Public header only.
 *
 * A tool picks the flag groups it accepts; flags outside them stay unknown options. */
#ifndef KDRT_TOOLS_VIEW_OPTS_H
#define KDRT_TOOLS_VIEW_OPTS_H

#include "kdrt.h"

#include <stdbool.h>
#include <stdio.h>

#define VIEW_OPTS_MAX_LIGHTS 64
#define VIEW_OPTS_MAX_MATERIALS 64

enum {
    VO_SIZE = 1u << 0,      /* --size WxH */
    VO_CAMERA = 1u << 1,    /* --eye --look-at --up --fov --view fit --orbit */
    VO_LIGHTS = 1u << 2,    /* --light --attenuation --area-samples */
    VO_MATERIALS = 1u << 3, /* --material */
    VO_SHADING = 1u << 4,   /* --max-depth --no-shadows --ambient --background --threads */
    VO_AA = 1u << 5,        /* --aa off|adaptive|jitter|N --aa-threshold --aa-depth */
    VO_AA_BASIC = 1u << 6,  /* --aa off|adaptive (the progressive job's final pass) */
    VO_SCHEDULE = 1u << 7,  /* --schedule */
    VO_TILES = 1u << 8,     /* --tile --seed */
};

typedef struct view_opts {
    const char *prog;       /* "kdrender", for messages */
    long width, height, max_size;
    float eye[3], look[3], up[3], fov, orbit[2], attenuation[3];
    bool have_eye, have_look, fit, have_orbit;
    const char *lights[VIEW_OPTS_MAX_LIGHTS];       /* validated specs, applied after loading */
    const char *materials[VIEW_OPTS_MAX_MATERIALS];
    int nlights, nmaterials;
} view_opts;

/* Defaults: the given image size (at most max_size per side), camera fitted from +z, no lights. */
void view_opts_init(view_opts *o, const char *prog, long width, long height, long max_size);

/* Try argv[*i] as one of the flags of `groups`, storing camera/scene flags in o and render flags
 * in ro; *i advances past a value. Returns 1 when consumed, 0 when not such a flag, -1 when the
 * value is missing, -2 when the value is bad (*value is set), -3 for another usage error already
 * reported on err (err may be NULL to stay silent, as MPI ranks other than 0 do). */
int view_opts_parse(view_opts *o, kdrt_render_options *ro, unsigned groups, int argc, char **argv, int *i,
                    const char **value, FILE *err);

/* Checks once all flags are parsed (--eye needs --look-at unless --view fit). Returns 0 or 1. */
int view_opts_check(const view_opts *o, FILE *err);

/* Apply the --material overrides, then add the --light lights. Returns 0, or 1 (usage) with a
 * message on err. Deterministic: every MPI rank applying it to the same scene gets the same. */
int view_opts_apply_scene(const view_opts *o, kdrt_scene *scene, FILE *err);

/* The start camera: explicit, or fitted to the scene looking from +z and a little above, then
 * --orbit. Returns 0, 1 (usage: bad camera) or 2 (input: fitting needs triangles; `input` names
 * the scene in the message). */
int view_opts_camera(const view_opts *o, kdrt_scene *scene, const char *input, kdrt_camera **out, FILE *err);

/* The --help lines of one group (no heading; defaults from o). */
void view_opts_usage(FILE *f, unsigned group, const view_opts *o);

#endif
