# Sources of libkdrt, one group per subsystem.
kdrt_sources = files(
  'api/job.c', 'api/query.c', 'api/render.c', 'api/scene.c', 'api/tree.c',
  'camera/camera.c',
  'core/status.c', 'core/util.c',
  'io/kdtree_file.c', 'io/mtl.c', 'io/obj.c', 'io/text.c',
  'kdtree/build.c', 'kdtree/traverse.c', 'kdtree/triangle.c', 'kdtree/leafrows.c',
  'render/frame.c', 'render/image.c', 'render/progressive.c', 'render/sample.c', 'render/shade.c',
  'scene/scene.c',
)

kdrt_deps = [m_dep, thread_dep, openmp_dep, cglm_dep, zlib_dep, xxhash_dep, stb_dep]
kdrt_c_args = ['-DKDRT_BUILDING_LIBRARY']
if get_option('native')
  kdrt_c_args += ['-march=native']
endif

mapfile = meson.current_source_dir() / 'kdrt.map'

# Static variant: everything visible, for internal unit tests.
kdrt_static = static_library('kdrt_internal', kdrt_sources,
  include_directories: [inc_public, inc_lib],
  c_args: kdrt_c_args,
  dependencies: kdrt_deps,
  pic: true)

# Every symbol resolved at link time (a missing dependency is a link error, not a load-time
# one), except when b_lundef is off: sanitizer builds (make sanitize, make tsan) leave their
# runtime's symbols to the executable, as clang's -fsanitize=thread requires.
kdrt_link_args = ['-Wl,--version-script=' + mapfile]
if get_option('b_lundef')
  kdrt_link_args += ['-Wl,--no-undefined']
endif

kdrt_shared = shared_library('kdrt', kdrt_sources,
  include_directories: [inc_public, inc_lib],
  c_args: kdrt_c_args,
  dependencies: kdrt_deps,
  gnu_symbol_visibility: 'hidden',
  link_args: kdrt_link_args,
  link_depends: mapfile,
  version: meson.project_version(),
  soversion: kdrt_major,
  install: true)

install_headers('../include/kdrt.h')

kdrt_dep = declare_dependency(link_with: kdrt_shared, include_directories: inc_public)
kdrt_internal_dep = declare_dependency(link_with: kdrt_static,
  include_directories: [inc_public, inc_lib],
  dependencies: kdrt_deps)

pkg = import('pkgconfig')
pkg.generate(kdrt_shared,
  name: 'kdrt',
  description: 'SAH kD-tree ray tracing of triangle scenes',
  filebase: 'kdrt')
