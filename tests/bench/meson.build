# Benchmarks: run by hand (see each file's header); not part of `meson test`.
bench_obj = executable('bench_obj', 'bench_obj.c', dependencies: [kdrt_dep, zlib_dep])

# Ray queries, compared with Embree 3 when it is installed (option 'embree').
embree_dep = cc.find_library('embree3', required: get_option('embree'))
bench_rays_args = []
if embree_dep.found() and cc.has_header('embree3/rtcore.h')
  bench_rays_args += ['-DKDRT_HAVE_EMBREE']
endif
bench_rays = executable('bench_rays', 'bench_rays.c', c_args: bench_rays_args,
  dependencies: [kdrt_internal_dep, embree_dep])

# .kdtree load (with verification) against build time.
bench_load = executable('bench_load', 'bench_load.c', dependencies: [kdrt_dep])

# Frame rendering: 512x512, 1 and 2 threads, each OpenMP schedule (see the file's header).
bench_render = executable('bench_render', 'bench_render.c', dependencies: [kdrt_dep, m_dep])
bench_embree_secondary = executable('bench_embree_secondary', 'bench_embree_secondary.c', c_args: bench_rays_args, dependencies: [kdrt_dep, embree_dep, openmp_dep, m_dep])

# Progressive render jobs against one-shot kdrt_render: level times, balance, accuracy, latency.
bench_progressive = executable('bench_progressive', 'bench_progressive.c',
  dependencies: [kdrt_dep, m_dep, thread_dep])

# The progressive job's ray order by itself: primary rays dense and in level order, libkdrt's
# tracers and (when found) Embree's (docs/progressive-cost.md).
bench_level_order = executable('bench_level_order', 'bench_level_order.c', c_args: bench_rays_args,
  dependencies: [kdrt_internal_dep, embree_dep, m_dep])
