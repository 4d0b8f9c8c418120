/* kdrt.h - libkdrt, Whitted-style ray tracing of large triangle scenes on multi-core CPUs.
 *
 * libkdrt loads Wavefront OBJ/MTL scenes, builds a Surface Area Heuristic kD-tree over their
 * triangles (Wald & Havran 2006, O(N log N) event sweep), answers closest-hit and any-hit ray
 * queries, and renders images with Phong shading, shadows, reflection and refraction.
 *
 * USAGE
 *
 *     kdrt_scene *scene = NULL;
 *     kdrt_tree *tree = NULL;
 *     if (kdrt_scene_load("bunny.obj", NULL, &scene) != KDRT_OK) {
 *         fprintf(stderr, "%s\n", kdrt_last_error());      // "bunny.obj:12: bad vertex index"
 *         return 1;
 *     }
 *     kdrt_status s = kdrt_tree_build(scene, NULL, &tree);  // the tree retains the scene
 *     kdrt_scene_release(scene);                             // so we may drop ours now
 *     kdrt_ray ray = {{0, 0.1f, 1}, 0.0f, {0, 0, -1}, INFINITY};
 *     kdrt_hit hit;
 *     if (s == KDRT_OK && kdrt_tree_intersect(tree, &ray, &hit) == KDRT_OK && hit.prim != KDRT_INVALID_ID)
 *         printf("hit triangle %u at t=%g\n", hit.prim, hit.t);
 *     kdrt_tree_release(tree);
 *
 * ERRORS
 *   Every fallible function returns a kdrt_status: KDRT_OK (0) or a negative code. Results come
 *   back through out-parameters, which are left untouched (or set to NULL for handles) on failure.
 *   kdrt_last_error() returns a thread-local detail message for the last failure on the calling
 *   thread ("scene.obj:1234: face index 9000 out of range (8123 vertices)"). The library never
 *   prints; warnings reach the caller through callbacks. Published status values never change.
 *
 * OWNERSHIP
 *   Handles are opaque and reference counted where sharing is real: a tree keeps its scene alive,
 *   a render job keeps its tree and camera settings alive. A function that creates a handle gives
 *   the caller one reference; kdrt_X_release() drops it (and frees the object when it was the
 *   last); kdrt_X_retain() adds one. Release functions accept NULL. Buffers passed in are copied
 *   unless a function's documentation says they are borrowed, and for how long.
 *
 * THREADS
 *   All functions are thread-safe on distinct handles. A scene may be modified by one thread at a
 *   time, and only while no tree built from it is being built; a tree is immutable once built, so
 *   any number of threads may query one tree at once. kdrt_last_error() is per thread.
 *
 * VERSIONS
 *   KDRT_VERSION_* give the version of this header, kdrt_version_string() that of the library at
 *   run time. The shared library's soname follows KDRT_VERSION_MAJOR.
 */
#ifndef KDRT_H
#define KDRT_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define KDRT_VERSION_MAJOR 0
#define KDRT_VERSION_MINOR 1
#define KDRT_VERSION_PATCH 0
/** Version as one integer, MAJOR*10000 + MINOR*100 + PATCH. */
#define KDRT_VERSION_NUMBER (KDRT_VERSION_MAJOR * 10000 + KDRT_VERSION_MINOR * 100 + KDRT_VERSION_PATCH)

/* KDRT_API marks exported functions; a user may predefine it (e.g. for a static build). */
#ifndef KDRT_API
#  if defined(_WIN32)
#    define KDRT_API __declspec(dllimport)
#  elif defined(__GNUC__) && defined(KDRT_BUILDING_LIBRARY)
#    define KDRT_API __attribute__((visibility("default")))
#  else
#    define KDRT_API
#  endif
#endif

/** Index meaning "none": the prim of a missed ray, an absent material or normal. */
#define KDRT_INVALID_ID 0xffffffffu

/* ------------------------------------------------------------------------------------------ */
/* Version and status                                                                          */
/* ------------------------------------------------------------------------------------------ */

/** The library's version, "MAJOR.MINOR.PATCH". Static storage; thread-safe. @since 0.1 */
KDRT_API const char *kdrt_version_string(void);

/** The library's version as KDRT_VERSION_NUMBER encodes it, for run-time checks. @since 0.1 */
KDRT_API uint32_t kdrt_version_number(void);

/* X(NAME, value, message). Values are published and never change; new codes are appended. */
#define KDRT_STATUS_MAP(X)                                                                      \
    X(OK, 0, "success")                                                                         \
    X(ERR_INVALID_ARGUMENT, -1, "invalid argument")                                             \
    X(ERR_OUT_OF_MEMORY, -2, "out of memory")                                                   \
    X(ERR_IO, -3, "input/output error")                                                         \
    X(ERR_PARSE, -4, "malformed scene file")                                                    \
    X(ERR_FORMAT, -5, "malformed or inconsistent .kdtree file")                                 \
    X(ERR_VERSION, -6, "unsupported file format version")                                       \
    X(ERR_CHECKSUM, -7, "checksum mismatch")                                                    \
    X(ERR_CANCELLED, -8, "operation cancelled")                                                 \
    X(ERR_UNSUPPORTED, -9, "unsupported feature")                                               \
    X(ERR_INVALID_STATE, -10, "operation not allowed in the object's current state")            \
    X(ERR_LIMIT, -11, "input exceeds a size limit")                                             \
    X(ERR_INTERNAL, -12, "internal error")

typedef enum kdrt_status {
#define KDRT_X_ENUM(name, value, message) KDRT_##name = value,
    KDRT_STATUS_MAP(KDRT_X_ENUM)
#undef KDRT_X_ENUM
    KDRT_STATUS_FORCE_INT32 = -0x7fffffff
} kdrt_status;

/** The enumerator's name, e.g. "KDRT_ERR_PARSE"; "KDRT_UNKNOWN_STATUS" for unknown values.
 *  Static storage; thread-safe. @since 0.1 */
KDRT_API const char *kdrt_status_name(kdrt_status status);

/** A short English description of a status, e.g. "malformed scene file". Static storage;
 *  thread-safe. @since 0.1 */
KDRT_API const char *kdrt_status_string(kdrt_status status);

/** Detail of the last failure on the calling thread ("" when none). The pointer stays valid
 *  until the next libkdrt call on this thread. Thread-local; thread-safe. @since 0.1 */
KDRT_API const char *kdrt_last_error(void);

/* ------------------------------------------------------------------------------------------ */
/* Handles                                                                                     */
/* ------------------------------------------------------------------------------------------ */

typedef struct kdrt_scene kdrt_scene;   /**< triangles, materials, lights */
typedef struct kdrt_tree kdrt_tree;     /**< SAH kD-tree over a scene's triangles */
typedef struct kdrt_camera kdrt_camera; /**< pinhole camera */
typedef struct kdrt_job kdrt_job;       /**< asynchronous progressive render */

/** Warning callback used while loading: message is "file:line: text"; borrowed for the call. */
typedef void (*kdrt_warning_fn)(void *user, const char *message);

/* ------------------------------------------------------------------------------------------ */
/* Scene: materials                                                                            */
/* ------------------------------------------------------------------------------------------ */

/** Phong material, after the original design and the MTL format.
 *
 *  Colours are linear RGB in [0, inf). The MTL reader fills it as follows:
 *    Ka -> ambient, Kd -> diffuse, Ks -> specular, Ke -> emission, Ns -> shininess,
 *    Ni -> ior, d -> transparency = 1 - d, Tr -> transparency, Tf -> transmission_filter.
 *  and then `illum` (kept in illum) decides which effects are on:
 *    0   colour = Kd only, no lighting (reflectivity 0, transparency 0, specular 0)
 *    1   diffuse + ambient (specular forced to 0)
 *    2   Phong: ambient + diffuse + specular highlights
 *    3   2 + mirror reflection, reflectivity = max component of Ks
 *    4   3 + transparency ("glass"), refraction off (ior forced to 1)
 *    5   like 3 (Fresnel reflection is approximated by the same mirror term)
 *    6   2 + refraction with ior, reflectivity = max(Ks)
 *    7   like 6 (Fresnel approximated)
 *    8   like 3 (reflection without ray-traced recursion in the spec; we trace it)
 *    9   like 4
 *  An MTL file without `illum` gives illum 2. For illum 4, 6, 7 and 9 without `d` or `Tr`,
 *  transparency is the largest component of Tf when Tf is given, else 1 (clear glass). Values
 *  outside the documented ranges are clamped by
 *  the renderer, not rejected, except NaN, which kdrt_scene_add_material() rejects. */
typedef struct kdrt_material {
    float ambient[3];             /**< Ka, default 0 0 0 */
    float diffuse[3];             /**< Kd, default 0.8 0.8 0.8 */
    float specular[3];            /**< Ks, default 0 0 0 */
    float emission[3];            /**< Ke, default 0 0 0; non-zero makes triangles area lights */
    float transmission_filter[3]; /**< Tf, default 1 1 1 */
    float shininess;              /**< Ns, Phong exponent, default 10 */
    float reflectivity;           /**< fraction of mirror reflection in [0, 1], default 0 */
    float transparency;           /**< fraction transmitted in [0, 1], default 0 */
    float ior;                    /**< Ni, index of refraction, default 1 */
    int32_t illum;                /**< MTL illumination model 0..9, default 2 */
} kdrt_material;

/** Fill m with the defaults listed above. @since 0.1 */
KDRT_API void kdrt_material_init(kdrt_material *m);

/* ------------------------------------------------------------------------------------------ */
/* Scene: lights                                                                               */
/* ------------------------------------------------------------------------------------------ */

typedef enum kdrt_light_type {
    KDRT_LIGHT_POINT = 0,     /**< position */
    KDRT_LIGHT_SPOT = 1,      /**< position, direction, cone_angle, spot_exponent */
    KDRT_LIGHT_AREA = 2,      /**< parallelogram: position (a corner), edge_u, edge_v */
    KDRT_LIGHT_TRIANGLES = 3  /**< the emissive triangles of one material (material) */
} kdrt_light_type;

/** A light source. Radiance reaching a point at distance d is
 *      color * intensity / (attenuation[0] + attenuation[1]*d + attenuation[2]*d*d)
 *  times, for spots, max(0, cos(angle to direction))^spot_exponent inside the cone and 0 outside.
 *  Area lights shade by stratified sampling over their surface (soft shadows). */
typedef struct kdrt_light {
    int32_t type;           /**< kdrt_light_type */
    uint32_t material;      /**< KDRT_LIGHT_TRIANGLES: emissive material index */
    float position[3];      /**< point/spot: position; area: one corner */
    float direction[3];     /**< spot: axis of the cone (need not be normalised) */
    float edge_u[3];        /**< area: first edge from the corner */
    float edge_v[3];        /**< area: second edge from the corner */
    float color[3];         /**< linear RGB, default 1 1 1 */
    float intensity;        /**< scale of color, default 1 */
    float attenuation[3];   /**< a, b, c of 1/(a + b d + c d^2), default 1 0 0 */
    float cone_angle;       /**< spot: half angle of the cone in radians, default pi/4 */
    float spot_exponent;    /**< spot: fall-off exponent towards the cone's edge, default 1 */
} kdrt_light;

/** Fill l with a white unit point light at the origin with no distance fall-off. @since 0.1 */
KDRT_API void kdrt_light_init(kdrt_light *l);

/* ------------------------------------------------------------------------------------------ */
/* Scene                                                                                       */
/* ------------------------------------------------------------------------------------------ */

/** Options for kdrt_scene_load(). Initialise with kdrt_load_options_init(). */
typedef struct kdrt_load_options {
    kdrt_warning_fn warning;   /**< called for each warning (missing MTL, ...); may be NULL */
    void *warning_user;        /**< passed to warning */
    uint32_t flags;            /**< KDRT_LOAD_* bits */
    uint32_t reserved;         /**< must be 0 */
} kdrt_load_options;

#define KDRT_LOAD_IGNORE_NORMALS   0x1u /**< drop vn data (geometric normals are used) */
#define KDRT_LOAD_IGNORE_TEXCOORDS 0x2u /**< drop vt data */
#define KDRT_LOAD_IGNORE_MTL       0x4u /**< do not read mtllib files; default material only */

/** Fill o with defaults (no warning callback, no flags). @since 0.1 */
KDRT_API void kdrt_load_options_init(kdrt_load_options *o);

/** Load a Wavefront OBJ file (".obj", or gzip-compressed ".obj.gz") with its MTL libraries.
 *  Polygons are triangulated (ear clipping, correct for concave polygons); negative indices,
 *  CRLF and tabs are accepted; a missing MTL file is a warning and its materials become the
 *  default material. Per-vertex normals and texture coordinates are kept only when present.
 *  @param options  may be NULL for defaults
 *  @param out      receives a new scene with one reference; set to NULL on failure
 *  @return KDRT_ERR_IO (cannot open/read), KDRT_ERR_PARSE (malformed line; kdrt_last_error()
 *          says "file:line: what"), KDRT_ERR_LIMIT (more than 2^31 elements or an overlong
 *          line), KDRT_ERR_OUT_OF_MEMORY, KDRT_ERR_INVALID_ARGUMENT (NULL path or out).
 *  Thread-safe. @since 0.1 */
KDRT_API kdrt_status kdrt_scene_load(const char *path, const kdrt_load_options *options,
                                     kdrt_scene **out);

/** Create an empty scene (no triangles, no materials, no lights). @since 0.1 */
KDRT_API kdrt_status kdrt_scene_create(kdrt_scene **out);

/** Add one reference to scene. NULL is ignored. Thread-safe. @since 0.1 */
KDRT_API void kdrt_scene_retain(kdrt_scene *scene);

/** Drop one reference; the last one frees the scene. NULL is ignored. Thread-safe. @since 0.1 */
KDRT_API void kdrt_scene_release(kdrt_scene *scene);

/** Append a triangle mesh, copying the arrays.
 *  @param positions     vertex_count * 3 floats (x y z), finite
 *  @param vertex_count  number of vertices
 *  @param indices       triangle_count * 3 vertex indices (< vertex_count)
 *  @param normals       NULL, or vertex_count * 3 floats: per-vertex shading normals
 *  @param texcoords     NULL, or vertex_count * 2 floats: per-vertex (u, v)
 *  @param material      material index for all these triangles (< material count), or
 *                       KDRT_INVALID_ID for the default material
 *  @param first_triangle  if not NULL, receives the scene-wide index of the first new triangle
 *  @return KDRT_ERR_INVALID_ARGUMENT (NULL arrays, index out of range, NaN/Inf coordinates),
 *          KDRT_ERR_INVALID_STATE (a tree was already built from this scene: scenes are frozen
 *          once indexed), KDRT_ERR_LIMIT, KDRT_ERR_OUT_OF_MEMORY. On failure the scene is
 *          unchanged. Not thread-safe on the same scene. @since 0.1 */
KDRT_API kdrt_status kdrt_scene_add_mesh(kdrt_scene *scene, const float *positions,
                                         uint32_t vertex_count, const uint32_t *indices,
                                         uint32_t triangle_count, const float *normals,
                                         const float *texcoords, uint32_t material,
                                         uint32_t *first_triangle);

/** Append a copy of a material; its index is stored in *index (may be NULL). The name is copied
 *  (NULL or "" gives "material<N>"). Errors: KDRT_ERR_INVALID_ARGUMENT (NULL, NaN fields),
 *  KDRT_ERR_LIMIT. Not thread-safe on the same scene. @since 0.1 */
KDRT_API kdrt_status kdrt_scene_add_material(kdrt_scene *scene, const kdrt_material *material,
                                             const char *name, uint32_t *index);

/** Append a copy of a light; its index is stored in *index (may be NULL). Lights may be added
 *  and removed after a tree is built, but not while a render reads the scene.
 *  Errors: KDRT_ERR_INVALID_ARGUMENT (NULL, unknown type, NaN or infinite fields, negative or
 *  all-zero attenuation, material out of range, a spot light with a zero direction, a cone
 *  angle outside (0, pi] or a negative exponent, an area light whose edges span no area).
 *  @since 0.1 */
KDRT_API kdrt_status kdrt_scene_add_light(kdrt_scene *scene, const kdrt_light *light,
                                          uint32_t *index);

/** Remove light `index`; later lights move down by one. KDRT_ERR_INVALID_ARGUMENT when out of
 *  range. @since 0.1 */
KDRT_API kdrt_status kdrt_scene_remove_light(kdrt_scene *scene, uint32_t index);

/** Summary of a scene's contents. */
typedef struct kdrt_scene_info {
    uint64_t triangle_count;
    uint64_t vertex_count;    /**< positions */
    uint64_t normal_count;    /**< 0 when the scene has no per-vertex normals */
    uint64_t texcoord_count;  /**< 0 when the scene has no texture coordinates */
    uint32_t material_count;
    uint32_t light_count;
    uint32_t warning_count;   /**< warnings reported while loading */
    uint32_t group_count;     /**< OBJ `g`/`o` names seen */
    float bounds_min[3];      /**< axis-aligned box of all vertices used by triangles */
    float bounds_max[3];      /**< (min > max when the scene has no triangles) */
    uint64_t memory_bytes;    /**< heap bytes held by the scene */
} kdrt_scene_info;

/** Fill *info. Errors: KDRT_ERR_INVALID_ARGUMENT. Thread-safe for concurrent readers. @since 0.1 */
KDRT_API kdrt_status kdrt_scene_get_info(const kdrt_scene *scene, kdrt_scene_info *info);

/** Copy material `index` into *material. Errors: KDRT_ERR_INVALID_ARGUMENT. @since 0.1 */
KDRT_API kdrt_status kdrt_scene_get_material(const kdrt_scene *scene, uint32_t index,
                                             kdrt_material *material);

/** Name of material `index`, or NULL when out of range. Borrowed: valid while the scene lives.
 *  @since 0.1 */
KDRT_API const char *kdrt_scene_material_name(const kdrt_scene *scene, uint32_t index);

/** Replace material `index` with a copy of *material (e.g. a material override from a tool).
 *  Errors: KDRT_ERR_INVALID_ARGUMENT. Not while a render reads the scene. @since 0.1 */
KDRT_API kdrt_status kdrt_scene_set_material(kdrt_scene *scene, uint32_t index,
                                             const kdrt_material *material);

/** Replace the default material, the one of triangles without a material (OBJ faces before any
 *  usemtl, meshes added with KDRT_INVALID_ID, every triangle of a scene without materials); it
 *  starts as kdrt_material_init() gives it. Copied. Not stored in .kdtree files (set it again
 *  after kdrt_tree_load(), as tools apply material overrides). Errors: KDRT_ERR_INVALID_ARGUMENT
 *  (NULL, a NaN or infinite field). Not while a render reads the scene; a render job picks the
 *  change up at its next kdrt_job_restart(). @since 0.1 */
KDRT_API kdrt_status kdrt_scene_set_default_material(kdrt_scene *scene, const kdrt_material *material);

/** Copy the default material into *material. Errors: KDRT_ERR_INVALID_ARGUMENT. @since 0.1 */
KDRT_API kdrt_status kdrt_scene_get_default_material(const kdrt_scene *scene, kdrt_material *material);

/** Copy light `index` into *light. Errors: KDRT_ERR_INVALID_ARGUMENT. @since 0.1 */
KDRT_API kdrt_status kdrt_scene_get_light(const kdrt_scene *scene, uint32_t index,
                                          kdrt_light *light);

/** Triangle `index`: its three vertex positions (9 floats, x y z per vertex) and its material
 *  index (KDRT_INVALID_ID for the default material); either out-pointer may be NULL.
 *  Errors: KDRT_ERR_INVALID_ARGUMENT. Thread-safe for concurrent readers. @since 0.1 */
KDRT_API kdrt_status kdrt_scene_get_triangle(const kdrt_scene *scene, uint64_t index,
                                             float vertices[9], uint32_t *material);

/** Borrow the scene's arrays without copying: positions (vertex_count*3 floats) and the triangle
 *  vertex indices (triangle_count*3). Valid while the scene lives and is not modified.
 *  Errors: KDRT_ERR_INVALID_ARGUMENT. @since 0.1 */
KDRT_API kdrt_status kdrt_scene_get_arrays(const kdrt_scene *scene, const float **positions,
                                           const uint32_t **indices);

/* ------------------------------------------------------------------------------------------ */
/* kD-tree                                                                                     */
/* ------------------------------------------------------------------------------------------ */

/** Build progress: fraction in [0, 1]. Return nonzero to cancel (KDRT_ERR_CANCELLED). May be
 *  called from any thread of the build, but never from two at once. */
typedef int (*kdrt_progress_fn)(void *user, double fraction);

/** Options for kdrt_tree_build(). Initialise with kdrt_build_options_init(). */
typedef struct kdrt_build_options {
    float cost_traversal;      /**< SAH cost of one traversal step, default in kdrt_build_options_init */
    float cost_intersect;      /**< SAH cost of one triangle test */
    float empty_bonus;         /**< lambda in [0, 1): cost reduction for cutting off empty space */
    uint32_t max_depth;        /**< 0 = automatic (8 + 1.3 log2 N) */
    uint32_t min_leaf_size;    /**< never split nodes with at most this many triangles */
    int32_t threads;           /**< 0 = all cores; the tree does not depend on it */
    kdrt_progress_fn progress; /**< may be NULL */
    void *progress_user;
} kdrt_build_options;

/** Fill o with the defaults: cost_traversal 1, cost_intersect 0.25, empty_bonus 0.1, max_depth 0
 *  (automatic), min_leaf_size 0, threads 0, no progress callback. They were chosen by measuring
 *  ray throughput and SAH cost on bunny, dragon and sibenik (figures in lib/api/tree.c). @since 0.1 */
KDRT_API void kdrt_build_options_init(kdrt_build_options *o);

/** Build an SAH kD-tree over all triangles of scene. The tree retains the scene, which is then
 *  frozen (no more meshes). Deterministic: the same scene and options give the same tree for
 *  any thread count. Errors: KDRT_ERR_INVALID_ARGUMENT, KDRT_ERR_CANCELLED,
 *  KDRT_ERR_OUT_OF_MEMORY. @since 0.1 */
KDRT_API kdrt_status kdrt_tree_build(kdrt_scene *scene, const kdrt_build_options *options,
                                     kdrt_tree **out);

/** Add one reference to tree; NULL is ignored. Thread-safe. @since 0.1 */
KDRT_API void kdrt_tree_retain(kdrt_tree *tree);
/** Drop one reference; the last frees the tree and releases its scene. NULL ok. @since 0.1 */
KDRT_API void kdrt_tree_release(kdrt_tree *tree);

/** The scene a tree indexes. Borrowed: valid while the tree lives. NULL for NULL. @since 0.1 */
KDRT_API kdrt_scene *kdrt_tree_scene(const kdrt_tree *tree);

/** Statistics of a built or loaded tree. */
typedef struct kdrt_tree_stats {
    uint64_t node_count;          /**< inner nodes + leaves */
    uint64_t leaf_count;
    uint64_t empty_leaf_count;
    uint64_t triangle_refs;       /**< entries in the leaf lists (after clipping) */
    uint64_t bytes;               /**< memory the tree's arrays take: 8 per node and 40 per leaf
                                       list entry (the leaves' triangles, copied leaf by leaf in
                                       the layout the traversal reads); a loaded tree adds its
                                       file's leaf lists and triangle records (4 per entry, 48 per
                                       triangle), which it keeps mapped. The file's own figure
                                       (kdrt_tree_file_info()) counts nodes, leaf lists and
                                       triangle records. */
    uint32_t max_depth;
    uint32_t reserved;
    double average_leaf_depth;
    double average_leaf_triangles; /**< over non-empty leaves */
    double sah_cost;              /**< expected cost of a random ray, relative units */
    double build_seconds;         /**< 0 for a tree loaded from a file */
} kdrt_tree_stats;

/** Fill *stats. Errors: KDRT_ERR_INVALID_ARGUMENT. Thread-safe. @since 0.1 */
KDRT_API kdrt_status kdrt_tree_get_stats(const kdrt_tree *tree, kdrt_tree_stats *stats);

/** A ray: points org + t*dir for t in [tnear, tfar]. dir need not be normalised; t is in units
 *  of |dir|. 32 bytes. */
typedef struct kdrt_ray {
    float org[3];
    float tnear;
    float dir[3];
    float tfar;
} kdrt_ray;

/** Closest hit: prim is the scene-wide triangle index, KDRT_INVALID_ID on a miss (t is then
 *  INFINITY); (u, v) are barycentrics: hit = (1-u-v) v0 + u v1 + v v2. 16 bytes. */
typedef struct kdrt_hit {
    float t;
    float u;
    float v;
    uint32_t prim;
} kdrt_hit;

/** Closest hit of one ray in [tnear, tfar]. The test is watertight: a ray through a shared edge
 *  or vertex of a closed mesh always hits one of the triangles. A ray with NaN components or a
 *  zero direction misses. Errors: KDRT_ERR_INVALID_ARGUMENT (NULL). Thread-safe. @since 0.1 */
KDRT_API kdrt_status kdrt_tree_intersect(const kdrt_tree *tree, const kdrt_ray *ray,
                                         kdrt_hit *hit);

/** Any hit in [tnear, tfar]: *occluded = 1 if some triangle is hit, else 0. Thread-safe.
 *  @since 0.1 */
KDRT_API kdrt_status kdrt_tree_occluded(const kdrt_tree *tree, const kdrt_ray *ray,
                                        int32_t *occluded);

/** A batch of rays in structure-of-arrays form, so numpy arrays pass without copies. All arrays
 *  are borrowed for the duration of the call. */
typedef struct kdrt_ray_batch {
    size_t count;
    const float *org;    /**< count*3 floats */
    const float *dir;    /**< count*3 floats */
    const float *tnear;  /**< count floats, or NULL for tnear_all */
    const float *tfar;   /**< count floats, or NULL for tfar_all */
    float tnear_all;
    float tfar_all;
} kdrt_ray_batch;

/** Closest hits of a batch: any output array may be NULL (not wanted). t[i] = INFINITY and
 *  prim[i] = KDRT_INVALID_ID on a miss. threads: 0 = all cores, 1 = the calling thread only.
 *  Results do not depend on threads, and equal kdrt_tree_intersect() bit for bit. Consecutive
 *  rays are walked through the tree four at a time (rays 4k..4k+3 as one packet, when their
 *  directions share signs), so a batch whose neighbours are coherent, such as an image's rays
 *  in 2 x 2 pixel blocks, is traced faster than one ray at a time.
 *  Errors: KDRT_ERR_INVALID_ARGUMENT. @since 0.1 */
KDRT_API kdrt_status kdrt_tree_intersect_batch(const kdrt_tree *tree, const kdrt_ray_batch *rays,
                                               float *t, uint32_t *prim, float *u, float *v,
                                               int32_t threads);

/** Any hits of a batch: occluded[i] = 1 or 0, as kdrt_tree_occluded() gives it, in packets of
 *  four like kdrt_tree_intersect_batch(). Errors: KDRT_ERR_INVALID_ARGUMENT. @since 0.1 */
KDRT_API kdrt_status kdrt_tree_occluded_batch(const kdrt_tree *tree, const kdrt_ray_batch *rays,
                                              uint8_t *occluded, int32_t threads);

/* ------------------------------------------------------------------------------------------ */
/* kD-tree files                                                                               */
/* ------------------------------------------------------------------------------------------ */

/* A .kdtree file holds a built tree together with its scene (geometry, materials, lights), so a
 * tree is built once and loaded many times. The format is specified in spec/kdtree-format.md;
 * these are the format versions this library writes (and, for the major, reads). */
#define KDRT_FILE_VERSION_MAJOR 1
#define KDRT_FILE_VERSION_MINOR 0

/** Write tree and its scene to path as a .kdtree file, atomically: the data go to a temporary
 *  file in the same directory, which is flushed (fsync) and renamed over path, so path holds
 *  either its old content or the complete new file; on any failure the temporary file is
 *  removed. The same scene and build options give a byte-identical file for any thread count
 *  (nothing machine- or time-dependent is stored; build_seconds is stored as 0). The file is
 *  created with mode 0644.
 *  @return KDRT_ERR_INVALID_ARGUMENT (NULL or empty argument), KDRT_ERR_IO (cannot create the
 *          temporary file, write, flush or rename; "disk full" on ENOSPC/EDQUOT),
 *          KDRT_ERR_OUT_OF_MEMORY, KDRT_ERR_UNSUPPORTED (big-endian host).
 *  Thread-safe (the tree is only read). @since 0.1 */
KDRT_API kdrt_status kdrt_tree_save(const kdrt_tree *tree, const char *path);

/** Load a .kdtree file written by kdrt_tree_save(). The file is memory-mapped read-only and its
 *  arrays (nodes, leaf lists, triangle records, vertices, index arrays) are used in place, without
 *  a copy or a rebuild; materials and lights are copied to the heap. Before anything is handed
 *  out, everything the spec requires is verified: magic number, version, header and section
 *  table, every offset and size against the file size, 64-byte alignment, the xxHash (XXH3)
 *  checksums of the header and of every section, and the structure (indices in range, no
 *  cycles, depth at most 64, splits inside their cells), so a damaged file gives an error, never
 *  a crash or a tree that later reads out of bounds. A file of a newer minor version is read
 *  (unknown sections are skipped). The new tree owns a new, frozen scene (kdrt_tree_scene());
 *  tree and scene share the mapping, which is unmapped when both are released, in either order.
 *  The file must not be truncated or rewritten in place while loaded (replacing it with
 *  kdrt_tree_save(), which renames, is safe). Statistics come from the file, build_seconds 0.
 *  @param out  receives the tree with one reference; set to NULL on failure
 *  @return KDRT_ERR_IO (cannot open or map), KDRT_ERR_FORMAT (malformed or inconsistent),
 *          KDRT_ERR_VERSION (another major version), KDRT_ERR_CHECKSUM (a checksum or the scene
 *          hash does not match), KDRT_ERR_UNSUPPORTED (triangle records of a test this build does
 *          not use; big-endian host), KDRT_ERR_OUT_OF_MEMORY, KDRT_ERR_INVALID_ARGUMENT (NULL).
 *          kdrt_last_error() names the file and the rule, e.g. "a.kdtree: section 'nodes' offset
 *          4096 + size 800 beyond file size 2048". Thread-safe. @since 0.1 */
KDRT_API kdrt_status kdrt_tree_load(const char *path, kdrt_tree **out);

/** Run every check of kdrt_tree_load() on a file, then unmap it; nothing is kept. Same errors as
 *  kdrt_tree_load(). Thread-safe. @since 0.1 */
KDRT_API kdrt_status kdrt_tree_verify_file(const char *path);

/** Flag of kdrt_tree_file_info(): describe the file as a JSON object instead of text. */
#define KDRT_FILE_INFO_JSON 0x1u

/** Verify a .kdtree file (as kdrt_tree_verify_file()) and describe it: format version, size,
 *  flags, scene hash, counts, bounds, build parameters, statistics and the section table (name,
 *  type, offset, size, checksum). Text is a few aligned lines meant for people; with
 *  KDRT_FILE_INFO_JSON it is one JSON object (keys format_version, file_size, flags, scene_hash,
 *  sections, unknown_sections, counts, build, bounds, stats). Like snprintf, at most size bytes
 *  are written to buf, always NUL-terminated when size > 0, and *needed (may be NULL) receives
 *  the size the whole description needs, NUL included: call with buf NULL and size 0 to learn it.
 *  @return the errors of kdrt_tree_verify_file(); KDRT_ERR_INVALID_ARGUMENT for a NULL path,
 *          NULL buf with size > 0, or unknown flags. Thread-safe. @since 0.1 */
KDRT_API kdrt_status kdrt_tree_file_info(const char *path, uint32_t flags, char *buf, size_t size,
                                         size_t *needed);

/** Hash of a scene's geometry and materials (positions, normals, texcoords, the per-triangle
 *  index arrays and the materials with their names; not the lights, which may change after a
 *  build): XXH3-64 over the scene sections as a .kdtree file stores them (spec, "Scene hash").
 *  Equal scenes give equal hashes on every machine. Use it to detect a stale file: compare
 *  kdrt_scene_hash() of a freshly loaded OBJ scene with kdrt_tree_scene_hash() of a loaded tree.
 *  Errors: KDRT_ERR_INVALID_ARGUMENT (NULL), KDRT_ERR_OUT_OF_MEMORY. Thread-safe for concurrent
 *  readers. @since 0.1 */
KDRT_API kdrt_status kdrt_scene_hash(const kdrt_scene *scene, uint64_t *hash);

/** kdrt_scene_hash() of the tree's scene: the same value for a freshly built tree and for that
 *  tree saved and loaded again (the loader checks the stored hash against it). Errors:
 *  KDRT_ERR_INVALID_ARGUMENT (NULL), KDRT_ERR_OUT_OF_MEMORY. Thread-safe. @since 0.1 */
KDRT_API kdrt_status kdrt_tree_scene_hash(const kdrt_tree *tree, uint64_t *hash);

/* ------------------------------------------------------------------------------------------ */
/* Camera                                                                                      */
/* ------------------------------------------------------------------------------------------ */

/* A pinhole camera: eye position, a point looked at, an up vector, the vertical field of view
 * and the image size in pixels. Image coordinates: x to the right, y downwards, pixel (i, j)
 * covers [i, i+1) x [j, j+1) and its centre is (i + 0.5, j + 0.5). The horizontal field of view
 * follows from the aspect ratio width/height.
 *
 * Valid parameters: all finite; eye != look_at; up not parallel to look_at - eye; fov in
 * (0, 180) degrees; width and height in [1, 65536]. Every setter and navigation operation
 * validates its result and returns KDRT_ERR_INVALID_ARGUMENT, leaving the camera unchanged,
 * otherwise. A camera may be used by one thread at a time while it is modified; renders copy the
 * camera when they start, so changing it afterwards does not affect a running render. */

/** Directions of the navigation operations. */
typedef enum kdrt_direction {
    KDRT_DIRECTION_UP = 0,
    KDRT_DIRECTION_DOWN = 1,
    KDRT_DIRECTION_LEFT = 2,
    KDRT_DIRECTION_RIGHT = 3
} kdrt_direction;

/** Create a camera. All vectors are copied.
 *  @param out  receives a camera with one reference; set to NULL on failure
 *  @return KDRT_ERR_INVALID_ARGUMENT (NULL pointers or invalid parameters, see above),
 *          KDRT_ERR_OUT_OF_MEMORY. Thread-safe. @since 0.1 */
KDRT_API kdrt_status kdrt_camera_create(const float eye[3], const float look_at[3],
                                        const float up[3], float fov_degrees, uint32_t width,
                                        uint32_t height, kdrt_camera **out);

/** Add one reference (a camera shared by several owners). NULL is ignored. Thread-safe.
 *  @since 0.1 */
KDRT_API void kdrt_camera_retain(kdrt_camera *camera);

/** Drop one reference; the last frees the camera. NULL is ignored. Thread-safe. @since 0.1 */
KDRT_API void kdrt_camera_release(kdrt_camera *camera);

/** Set eye, look-at point and up vector together. Errors: KDRT_ERR_INVALID_ARGUMENT.
 *  @since 0.1 */
KDRT_API kdrt_status kdrt_camera_set_view(kdrt_camera *camera, const float eye[3],
                                          const float look_at[3], const float up[3]);

/** Set the vertical field of view in degrees, in (0, 180). Errors: KDRT_ERR_INVALID_ARGUMENT.
 *  @since 0.1 */
KDRT_API kdrt_status kdrt_camera_set_fov(kdrt_camera *camera, float fov_degrees);

/** Set the image size in pixels. Errors: KDRT_ERR_INVALID_ARGUMENT. @since 0.1 */
KDRT_API kdrt_status kdrt_camera_set_size(kdrt_camera *camera, uint32_t width, uint32_t height);

/** Read the view: any out-pointer may be NULL. Errors: KDRT_ERR_INVALID_ARGUMENT (NULL camera).
 *  @since 0.1 */
KDRT_API kdrt_status kdrt_camera_get_view(const kdrt_camera *camera, float eye[3],
                                          float look_at[3], float up[3]);

/** Read the vertical field of view (degrees) and the image size; any out-pointer may be NULL.
 *  Errors: KDRT_ERR_INVALID_ARGUMENT (NULL camera). @since 0.1 */
KDRT_API kdrt_status kdrt_camera_get_lens(const kdrt_camera *camera, float *fov_degrees,
                                          uint32_t *width, uint32_t *height);

/** Tilt (turn) the view direction by `degrees` about the eye, which stays put; the look-at
 *  point moves on the sphere around the eye. LEFT/RIGHT turn about the up vector; UP/DOWN turn
 *  about the camera's right axis and rotate the up vector with the view, so repeated tilts never
 *  reach a degenerate view and a tilt is undone exactly by the opposite tilt (up is then the
 *  camera's orthonormal up). Errors: KDRT_ERR_INVALID_ARGUMENT (NULL, NaN, unknown direction).
 *  @since 0.1 */
KDRT_API kdrt_status kdrt_camera_tilt(kdrt_camera *camera, kdrt_direction direction,
                                      float degrees);

/** Zoom by moving the eye along the view direction (the field of view is kept, so perspective
 *  changes as with a real dolly): the distance from eye to look-at point is divided by factor.
 *  factor > 1 zooms in, 0 < factor < 1 zooms out. Errors: KDRT_ERR_INVALID_ARGUMENT (factor not
 *  finite and positive). @since 0.1 */
KDRT_API kdrt_status kdrt_camera_zoom(kdrt_camera *camera, float factor);

/** Orbit: move the camera by `degrees` around `centre` (NULL: the look-at point), rotating eye
 *  and look-at point together so the view of the centre is kept; the distance to the centre is
 *  preserved. LEFT/RIGHT rotate about the up vector through the centre (LEFT moves the camera
 *  towards its left), UP/DOWN about the camera's right axis through the centre (UP moves the
 *  camera up), rotating the up vector along as kdrt_camera_tilt() does.
 *  Errors: KDRT_ERR_INVALID_ARGUMENT. @since 0.1 */
KDRT_API kdrt_status kdrt_camera_orbit(kdrt_camera *camera, const float centre[3],
                                       kdrt_direction direction, float degrees);

/** "Fit the scene in view": keep the view direction, up vector and field of view, look at the
 *  centre of the box [bounds_min, bounds_max] and move the eye back until the box's bounding
 *  sphere lies inside the view frustum (both horizontally and vertically). A box of zero size is
 *  treated as a sphere of radius 1e-3 times the largest coordinate magnitude (or 1e-3).
 *  Errors: KDRT_ERR_INVALID_ARGUMENT (NULL, NaN, min > max). @since 0.1 */
KDRT_API kdrt_status kdrt_camera_fit(kdrt_camera *camera, const float bounds_min[3],
                                     const float bounds_max[3]);

/** kdrt_camera_fit() on the bounding box of a scene's triangles. Errors:
 *  KDRT_ERR_INVALID_ARGUMENT (NULL, or a scene without triangles). @since 0.1 */
KDRT_API kdrt_status kdrt_camera_fit_scene(kdrt_camera *camera, const kdrt_scene *scene);

/** The primary ray through image point (x, y) (pixel centres at i + 0.5; sub-pixel positions
 *  allowed, and points outside the image extrapolate the view): org = eye, dir of unit length,
 *  tnear = 0, tfar = INFINITY. Errors: KDRT_ERR_INVALID_ARGUMENT (NULL, NaN x or y).
 *  Thread-safe for concurrent readers. @since 0.1 */
KDRT_API kdrt_status kdrt_camera_ray(const kdrt_camera *camera, float x, float y, kdrt_ray *ray);

/* ------------------------------------------------------------------------------------------ */
/* Rendering                                                                                   */
/* ------------------------------------------------------------------------------------------ */

/* Whitted ray tracing with the Phong reflection model. For a hit with material m, unit shading
 * normal N (interpolated vertex normals when the triangle has them, the geometric normal
 * otherwise, both turned towards the incoming ray), unit view vector V and light vector L:
 *
 *   colour = m.emission
 *          + (1 - m.transparency) * ka * options.ambient
 *          + sum over lights and their samples, if the sample is not in shadow:
 *                E * ((1 - m.transparency) * m.diffuse * max(0, N.L)
 *                     + m.specular * max(0, R.V)^m.shininess),   R = 2(N.L)N - L
 *          + m.reflectivity * tint * trace(mirror ray, D - 2(D.N)N)
 *          + m.transparency * m.transmission_filter * trace(refracted ray)
 *
 * with ka = m.ambient, or m.diffuse when m.ambient is all zero (MTL files often leave Ka at 0),
 * tint = m.specular / max(m.specular) (1 1 1 when the specular colour is black), and E the light
 * reaching the point:
 *   point:  color * intensity / (a + b d + c d^2)
 *   spot:   the same times max(0, cos theta)^spot_exponent inside the cone, 0 outside
 *   area:   the parallelogram sampled on an s x s stratified jittered grid, s = round(sqrt(
 *           area_light_samples)); each sample is a point light of intensity intensity / s^2
 *   emissive triangles (KDRT_LIGHT_TRIANGLES, or automatically, see below): s*s samples spread
 *           over the triangles by area; a sample at distance d with cosine cos_l on the light
 *           carries emission * total_area * |cos_l| / (s^2 d^2).
 * Refraction uses Snell's law with eta = n1/n2, the media tracked along the path: camera rays
 * start outside every object (n = 1); a ray that enters a surface (dir . N_geometric < 0) goes
 * from the current medium into the surface's material (n2 = its ior), and one that leaves it
 * goes back to the medium it was in before entering (so water inside glass bends light by
 * 1.33/1.5 at their boundary, not 1.33/1; a ray leaving a material it was never seen to enter,
 * e.g. from a camera inside it, goes into the current medium). Reflected rays stay in their
 * medium. Under total internal reflection the transmitted share goes into the mirror direction
 * instead. Rays that leave the scene return options.background. Materials
 * with illum 0 return m.diffuse unlit. A secondary ray is traced only while the path's remaining
 * weight (the product of reflectivity/transparency factors, largest colour component) is at
 * least min_contribution and its depth is below max_depth (primary rays have depth 0).
 *
 * Lights: the scene's lights, and its emissive triangles (material emission != 0) as area
 * lights: those of a material with a KDRT_LIGHT_TRIANGLES light scaled by that light's colour
 * and intensity, those of any other emissive material with scale 1, whatever other lights the
 * scene has (set a material's emission to 0 to stop it lighting). When the scene has no lights
 * and no emissive triangles, a default white point light of intensity 1 without fall-off is
 * placed at the eye, raised along the camera's up vector by a quarter of the eye-to-look-at
 * distance ("headlight", so shadows fall visibly below objects).
 *
 * Secondary rays start at the hit point computed from the barycentrics, offset along the
 * geometric normal by 2^-18 times the largest vertex coordinate magnitude of the triangle
 * (and at least 2^-100), so self-intersection is avoided at any scene scale.
 *
 * Output: linear RGB floats, unclamped, row-major from the top-left pixel, 3 floats per pixel.
 * The result is a pure function of (tree, camera, options without threads/schedule/chunk/tile
 * size): identical bits for any thread count, schedule and tiling, and kdrt_render_tile() gives
 * exactly the corresponding region of kdrt_render(). Rays are traced in packets (pixel centres
 * and corners in 4 x 4 blocks, their shadow rays to a point or spot light, their reflected and
 * refracted rays in groups of four) whose rays each get exactly the hit they get alone, so
 * packets change the speed, never a pixel. */

/** Anti-aliasing modes. */
typedef enum kdrt_aa_mode {
    KDRT_AA_OFF = 0,      /**< one ray through each pixel centre */
    KDRT_AA_ADAPTIVE = 1, /**< rays at pixel corners; where the 4 corner colours of a pixel differ
                               by more than aa_threshold (in any channel, after clamping
                               to [0, 1]), 5 new rays (edge
                               midpoints and centre) split it into 4 quads, recursively up to
                               aa_max_depth; each quad contributes the mean of its corners */
    KDRT_AA_JITTER = 2,   /**< aa_grid x aa_grid jittered samples per pixel (seeded) */
    KDRT_AA_UNIFORM = 3   /**< aa_grid x aa_grid stratified samples at sub-cell centres */
} kdrt_aa_mode;

/** OpenMP schedules for the tiles of a frame. */
typedef enum kdrt_schedule {
    KDRT_SCHEDULE_STATIC = 0,
    KDRT_SCHEDULE_DYNAMIC = 1,
    KDRT_SCHEDULE_GUIDED = 2
} kdrt_schedule;

/** Options of kdrt_render() and kdrt_render_tile(). Initialise with kdrt_render_options_init(). */
typedef struct kdrt_render_options {
    uint32_t max_depth;          /**< maximum recursion depth of secondary rays, default 5 */
    float min_contribution;      /**< stop a path when its weight falls below, default 1/256 */
    float background[3];         /**< colour of rays that leave the scene, default 0 0 0 */
    float ambient[3];            /**< ambient light intensity, default 0.1 0.1 0.1 */
    uint32_t area_light_samples; /**< samples per area light, rounded to a square, default 16 */
    int32_t shadows;             /**< nonzero: trace shadow rays (default 1) */
    int32_t aa_mode;             /**< kdrt_aa_mode, default KDRT_AA_OFF */
    float aa_threshold;          /**< adaptive: colour difference that splits, default 0.1 */
    uint32_t aa_max_depth;       /**< adaptive: maximum subdivision depth, default 2 */
    uint32_t aa_grid;            /**< jitter/uniform: n of n x n samples, 1..64, default 4 */
    int32_t threads;             /**< 0 = all cores (default) */
    int32_t schedule;            /**< kdrt_schedule, default KDRT_SCHEDULE_DYNAMIC */
    uint32_t chunk;              /**< tiles per OpenMP chunk; 0 = 1 tile (static then deals
                                      tiles out in turn, not in contiguous blocks) */
    uint32_t tile_size;          /**< tile edge in pixels, 1..1024, default 16 */
    uint32_t reserved;           /**< must be 0 */
    uint64_t seed;               /**< seeds jitter and area-light sampling, default 0 */
    kdrt_progress_fn progress;   /**< kdrt_render / kdrt_render_tile: called on the calling thread
                                      with the fraction of tiles done (over both passes of
                                      adaptive AA) after each of the calling thread's own tiles
                                      once the fraction grew by 1 % (all threads' tiles count, but
                                      with several threads the reports are sparser), and once
                                      with 1 when the image is complete (that call's return
                                      value is ignored);
                                      nonzero stops the render: the call then returns
                                      KDRT_ERR_CANCELLED with rgb_out partly written. May be NULL
                                      (the default). Jobs require NULL (they report through their
                                      own callback). @since 0.1 */
    void *progress_user;         /**< passed to progress */
} kdrt_render_options;

/** Fill o with the defaults listed above. @since 0.1 */
KDRT_API void kdrt_render_options_init(kdrt_render_options *o);

/** Counts and time of one render. Ray counts do not depend on threads or schedule. */
typedef struct kdrt_render_stats {
    uint64_t primary_rays;     /**< first camera ray per pixel (or per pixel corner, adaptive) */
    uint64_t supersample_rays; /**< further camera rays of anti-aliasing */
    uint64_t shadow_rays;
    uint64_t reflection_rays;  /**< mirror rays, including total internal reflection */
    uint64_t refraction_rays;
    uint64_t pixels_supersampled; /**< pixels that took more than their base samples */
    double seconds;            /**< wall-clock time of the call */
    double mrays_per_second;   /**< all rays / seconds / 1e6 */
} kdrt_render_stats;

/** Render the camera's full image of tree's scene into rgb_out (width*height*3 floats, caller
 *  owned, written completely unless the progress callback cancelled). options may be NULL
 *  (defaults); stats may be NULL. Errors: KDRT_ERR_INVALID_ARGUMENT (NULL tree/camera/rgb_out,
 *  bad options), KDRT_ERR_OUT_OF_MEMORY, KDRT_ERR_CANCELLED (options->progress returned nonzero;
 *  rgb_out is then partly written). The tree and camera are only read; any number of renders may share
 *  them, but the scene's lights and materials must not change meanwhile. @since 0.1 */
KDRT_API kdrt_status kdrt_render(const kdrt_tree *tree, const kdrt_camera *camera,
                                 const kdrt_render_options *options, float *rgb_out,
                                 kdrt_render_stats *stats);

/** Render the sub-rectangle [x0, x0+w) x [y0, y0+h) of the camera's image into rgb_out (w*h*3
 *  floats, row-major, caller owned). The pixels are bit-identical to the same pixels of
 *  kdrt_render() with the same options, whatever the tiling (for distributing a frame over
 *  processes). stats may be NULL. Errors: KDRT_ERR_INVALID_ARGUMENT (rectangle empty or outside
 *  the image, NULL pointers, bad options), KDRT_ERR_OUT_OF_MEMORY, KDRT_ERR_CANCELLED (see
 *  kdrt_render). @since 0.1 */
KDRT_API kdrt_status kdrt_render_tile(const kdrt_tree *tree, const kdrt_camera *camera,
                                      const kdrt_render_options *options, uint32_t x0,
                                      uint32_t y0, uint32_t w, uint32_t h, float *rgb_out,
                                      kdrt_render_stats *stats);

/** Image file formats. */
typedef enum kdrt_image_format {
    KDRT_IMAGE_AUTO = 0, /**< from the extension: .png, .ppm, .pfm, .hdr (case-insensitive) */
    KDRT_IMAGE_PNG = 1,  /**< 8-bit sRGB */
    KDRT_IMAGE_PPM = 2,  /**< binary P6, 8-bit sRGB */
    KDRT_IMAGE_PFM = 3,  /**< "PF" 32-bit float little-endian, linear, unclamped, bottom row first */
    KDRT_IMAGE_HDR = 4   /**< Radiance RGBE (.hdr), linear, top row first, 8-bit mantissas with a
                              shared exponent (relative precision about 1/256 of the brightest
                              channel); negative and NaN values are written as 0, values above
                              1e38 as 1e38. @since 0.1 */
} kdrt_image_format;

/** Write an image of linear RGB floats (w*h*3, row-major from the top; borrowed for the call).
 *  PFM keeps the floats exactly, HDR (Radiance RGBE) approximately. 8-bit formats clamp each value to [0, 1] (NaN gives 0) and apply the sRGB transfer curve
 *  (IEC 61966-2-1) before rounding. The file is written to a temporary file in the same folder
 *  and renamed over path, so readers never see a partial image.
 *  Errors: KDRT_ERR_INVALID_ARGUMENT (NULL, zero size, unknown format or extension),
 *  KDRT_ERR_IO (cannot write; kdrt_last_error() names the file), KDRT_ERR_OUT_OF_MEMORY.
 *  Thread-safe. @since 0.1 */
KDRT_API kdrt_status kdrt_image_write(const char *path, const float *rgb, uint32_t w, uint32_t h,
                                      kdrt_image_format format);

/* ------------------------------------------------------------------------------------------ */
/* Progressive render jobs                                                                     */
/* ------------------------------------------------------------------------------------------ */

/* A job renders frames asynchronously on its own pool of pthreads, progressively (after the
 * original design, thesis sec. 2.3-2.4): it first traces a coarse grid, every grid_spacing-th
 * pixel in x and y (plus the last column and row, so every pixel lies inside a cell of traced
 * pixels), timing the traced pixels (in groups of 16, each traced as one packet of rays) into a
 * cost buffer, interpolates all
 * other pixels from the traced ones and reports that image; then it halves the spacing,
 * tracing only the pixels new to the finer grid (never one already traced), and reports the
 * interpolated image again, down to spacing 1, where every pixel has been traced exactly once.
 * With aa_mode KDRT_AA_ADAPTIVE a final adaptive-supersampling pass follows (the levels preview
 * with centre rays). The last image of a frame is bit-identical to kdrt_render() with the same
 * render options.
 *
 * Interpolation (KDRT_INTERP_BILINEAR, the default): a pixel at (x, y) inside the grid cell with
 * traced corners c00 (x0, y0), c10 (x1, y0), c01 (x0, y1), c11 (x1, y1) gets, with
 * fx = (x - x0) / (x1 - x0) and fy = (y - y0) / (y1 - y0),
 *     (1-fx)(1-fy) c00 + fx (1-fy) c10 + (1-fx) fy c01 + fx fy c11.
 * KDRT_INTERP_THESIS uses the original design's weights instead (eq. 2.4.9): with wx = 1 - fx,
 * wy = 1 - fy, W00 = sqrt(wx^2 + wy^2), W10 = sqrt(fx^2 + wy^2), W01 = sqrt(wx^2 + fy^2),
 * W11 = sqrt(fx^2 + fy^2), normalised to sum 1. Those do not reproduce a traced pixel at its own
 * position (weight 0.41 there), so images are blurrier and jump at traced pixels; bilinear has a
 * lower error at every level (tests/bench/bench_progressive.c measures both).
 *
 * Load balancing: each level's new pixels, as work items of 4 grid rows by 16 grid columns in
 * tile order, are split into threads * pieces_per_thread pieces by predicted time, the
 * prediction being the cost buffer of the previous level interpolated to the new pixels (the
 * first level assumes a uniform cost); worker threads take pieces in order. With one piece per
 * thread the pieces are equal; with more (the default, 4), the first `threads` pieces share
 * three quarters of the predicted time equally and the others the last quarter in halving
 * sizes, so that threads finishing early take the small pieces and an error of the prediction
 * does not leave a thread idle. The per-level ratio of the busiest
 * thread's tracing time (thread CPU time) to the mean is reported. A job without a callback
 * skips interpolating the levels (kdrt_job_copy_image() of a cancelled frame interpolates on
 * demand).
 *
 * Callback: after each level, from one of the job's worker threads (always the same one, never
 * two calls at once, never the caller's thread). progress->rgb is a read-only view of the image,
 * valid only during the call; kdrt_job_copy_image() copies it. The callback may call
 * kdrt_job_cancel(), kdrt_job_copy_image() and kdrt_job_get_stats() on its job, and must not
 * call kdrt_job_wait(), kdrt_job_restart() or kdrt_job_destroy() on it (they return
 * KDRT_ERR_INVALID_STATE there). Returning nonzero cancels the frame.
 *
 * Threads and state: the functions below may be called from any thread, but not concurrently on
 * the same job. The job retains the tree and copies camera and options. Idle workers sleep;
 * at the end of a level a worker that is done first polls for the others for about 50 us before
 * it sleeps. A process that also calls kdrt_render() shares the cores with libgomp's idle
 * threads, which spin for some milliseconds after each render (OMP_WAIT_POLICY, GOMP_SPINCOUNT):
 * a job frame started at once then runs up to 1.6x slower on two cores; OMP_WAIT_POLICY=passive
 * avoids that. Scene lights and
 * materials are read when a frame starts and while it runs: change them only while the job is
 * idle (after kdrt_job_cancel() and kdrt_job_wait()), then kdrt_job_restart(). */

/** Interpolation of untraced pixels between the traced pixels of a level. */
typedef enum kdrt_interpolation {
    KDRT_INTERP_BILINEAR = 0, /**< product weights (1-fx)(1-fy) ..., exact at traced pixels */
    KDRT_INTERP_THESIS = 1    /**< the original design's Euclidean weights (eq. 2.4.9) */
} kdrt_interpolation;

/** Options of a render job. Initialise with kdrt_job_options_init(). */
typedef struct kdrt_job_options {
    kdrt_render_options render; /**< shading and AA; render.threads = worker threads (0 = cores) */
    uint32_t grid_spacing;      /**< first level's spacing, a power of two in [1, 1024], default
                                     32; 1 renders the frame in one level (not progressive) */
    int32_t interpolation;      /**< kdrt_interpolation, default KDRT_INTERP_BILINEAR */
    uint32_t pieces_per_thread; /**< pieces per worker thread and level, 1..64, default 4 */
    uint32_t reserved;          /**< must be 0 */
} kdrt_job_options;

/** Fill o with the defaults listed above (render options as kdrt_render_options_init()).
 *  @since 0.1 */
KDRT_API void kdrt_job_options_init(kdrt_job_options *o);

/** What the callback is told after each level. */
typedef struct kdrt_job_progress {
    uint32_t frame;          /**< 1 for the first frame, +1 per kdrt_job_restart() */
    uint32_t level;          /**< 0 for the coarsest grid, +1 per level */
    uint32_t spacing;        /**< grid spacing of the level; 1: every pixel traced; 0: the
                                  adaptive supersampling pass */
    int32_t final;           /**< nonzero: the frame's full-quality image (its last report) */
    uint32_t width, height;
    uint64_t pixels_traced;  /**< distinct pixels traced so far in this frame */
    uint64_t rays;           /**< all rays traced so far in this frame */
    double seconds;          /**< since the frame started (kdrt_job_start / kdrt_job_restart) */
    double balance;          /**< this level: busiest thread's tracing time / mean (1 = even) */
    const float *rgb;        /**< width*height*3 linear RGB; borrowed, valid during the call */
} kdrt_job_progress;

/** Called after each level; return nonzero to cancel the frame. See "Callback" above. */
typedef int (*kdrt_job_fn)(void *user, const kdrt_job_progress *progress);

#define KDRT_JOB_MAX_LEVELS 16

/** One level of a frame (or its adaptive pass, spacing 0). */
typedef struct kdrt_job_level {
    uint32_t spacing;
    uint32_t reserved;
    uint64_t pixels;         /**< pixels traced in this level */
    double seconds;          /**< time from the frame's start until this level's image was ready */
    double busy_max;         /**< tracing seconds of the busiest worker thread in this level */
    double busy_mean;        /**< mean over the worker threads */
    double predicted;        /**< total tracing seconds predicted from the cost buffer (0 when
                                  there was no prediction: the first level) */
} kdrt_job_level;

/** Statistics of a job's current or last frame. */
typedef struct kdrt_job_stats {
    uint32_t frame;
    uint32_t level_count;    /**< levels finished so far (entries of levels[]) */
    int32_t threads;         /**< worker threads of the job */
    int32_t status;          /**< KDRT_OK: finished; KDRT_ERR_CANCELLED; KDRT_ERR_INVALID_STATE:
                                  still running */
    uint64_t pixels_traced;
    kdrt_render_stats render; /**< ray counts and seconds of the frame so far */
    kdrt_job_level levels[KDRT_JOB_MAX_LEVELS];
} kdrt_job_stats;

/** Start rendering tree's scene through camera asynchronously and return at once.
 *  @param options   NULL for defaults; copied
 *  @param callback  may be NULL (then use kdrt_job_wait() and kdrt_job_copy_image())
 *  @param out       receives the job; set to NULL on failure
 *  @return KDRT_ERR_INVALID_ARGUMENT (NULL tree/camera/out, bad options), KDRT_ERR_OUT_OF_MEMORY,
 *          KDRT_ERR_INTERNAL (a thread could not be created). @since 0.1 */
KDRT_API kdrt_status kdrt_job_start(kdrt_tree *tree, const kdrt_camera *camera,
                                    const kdrt_job_options *options, kdrt_job_fn callback,
                                    void *user, kdrt_job **out);

/** Start a new frame: cancels the current frame, waits until its work has stopped (one pixel's
 *  time per thread), and starts again with a copy of camera and options (either may be NULL to
 *  keep the previous one; the image size may change, the thread count stays the one given to
 *  kdrt_job_start()). Scene lights and materials are read again. Errors:
 *  KDRT_ERR_INVALID_ARGUMENT (NULL job, invalid options: nothing changes, a running frame goes
 *  on), KDRT_ERR_INVALID_STATE (called from the job's callback), KDRT_ERR_OUT_OF_MEMORY (the
 *  old frame is stopped and the job stays idle). @since 0.1 */
KDRT_API kdrt_status kdrt_job_restart(kdrt_job *job, const kdrt_camera *camera,
                                      const kdrt_job_options *options);

/** Ask the current frame to stop; returns at once (kdrt_job_wait() waits for it). No further
 *  callbacks are made for the frame. NULL is ignored. Thread-safe, callable from the callback.
 *  @since 0.1 */
KDRT_API void kdrt_job_cancel(kdrt_job *job);

/** Block until the current frame has finished or stopped after a cancel. Returns KDRT_OK when
 *  the frame was rendered completely, KDRT_ERR_CANCELLED when it was cancelled,
 *  KDRT_ERR_INVALID_STATE from the job's callback, KDRT_ERR_INVALID_ARGUMENT for NULL. @since 0.1 */
KDRT_API kdrt_status kdrt_job_wait(kdrt_job *job);

/** Copy the most recently reported image (width*height*3 floats into rgb_out, caller owned) and
 *  its size (width and height may be NULL). With rgb_out NULL only the size is returned, so a
 *  caller can size its buffer first. Allowed while the job is idle and from the callback.
 *  Errors: KDRT_ERR_INVALID_ARGUMENT (NULL job; rgb_out, width and height all NULL),
 *  KDRT_ERR_INVALID_STATE (running and not called from the callback, or no image reported
 *  yet). @since 0.1 */
KDRT_API kdrt_status kdrt_job_copy_image(const kdrt_job *job, float *rgb_out, uint32_t *width,
                                         uint32_t *height);

/** Fill *stats for the current or last frame. Allowed while the job is idle and from the
 *  callback. Errors: KDRT_ERR_INVALID_ARGUMENT, KDRT_ERR_INVALID_STATE. @since 0.1 */
KDRT_API kdrt_status kdrt_job_get_stats(const kdrt_job *job, kdrt_job_stats *stats);

/** Cancel, wait, stop the worker threads and free the job; releases the tree. NULL is ignored.
 *  Must not be called from the job's callback. @since 0.1 */
KDRT_API void kdrt_job_destroy(kdrt_job *job);

#ifdef __cplusplus
}
#endif

#endif /* KDRT_H */
