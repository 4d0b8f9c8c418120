/* obj.h - the Wavefront OBJ/MTL reader. */
#ifndef KDRT_IO_OBJ_H
#define KDRT_IO_OBJ_H

#include "scene/scene.h"

/* Read path (.obj or .obj.gz) and its mtllib files into a new scene. Errors carry
 * "file:line: what" in kdrt_last_error(). */
kdrt_status kdrt__obj_load(const char *path, const kdrt_load_options *options, kdrt_scene **out);

/* As kdrt__obj_load, with a line-length limit other than KDRT__TEXT_MAX_LINE (0 = default);
 * lets tests reach the overlong-line error without writing 256 MiB. */
kdrt_status kdrt__obj_load_limited(const char *path, const kdrt_load_options *options, size_t max_line,
                                   kdrt_scene **out);

#endif
