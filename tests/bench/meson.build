# Benchmarks: run by hand (see each file's header); not part of `meson test`.
bench_obj = executable('bench_obj', 'bench_obj.c', dependencies: [kdrt_dep, zlib_dep])
