/* mtl.h - the Wavefront MTL (material library) reader. */
#ifndef KDRT_IO_MTL_H
#define KDRT_IO_MTL_H

#include "scene/scene.h"

/* Read the materials of the MTL file at path into scene (appended in file order; a name defined
 * again, in this file or an earlier one, replaces the earlier definition in place and keeps its
 * index). When the file cannot be opened, *missing is set, nothing is added and KDRT_OK is
 * returned so the OBJ reader can turn it into a warning (kdrt_last_error() then holds
 * "path: strerror"). Warnings go to options->warning. Errors: KDRT_ERR_PARSE
 * ("file.mtl:line: what"), KDRT_ERR_IO (read failure), KDRT_ERR_LIMIT, KDRT_ERR_OUT_OF_MEMORY. */
kdrt_status kdrt__mtl_load(const char *path, const kdrt_load_options *options, kdrt_scene *scene,
                           bool *missing);

/* Apply the `illum` model to a material filled from MTL statements, as documented on
 * kdrt_material in kdrt.h. has_dissolve: `d` or `Tr` was given; has_filter: `Tf` was given. */
void kdrt__mtl_apply_illum(kdrt_material *m, bool has_dissolve, bool has_filter);

#endif
