project('libkdrt', 'c', 'cpp',
  version: '0.1.0',
  license: 'MIT',
  meson_version: '>= 1.0.0',
  default_options: [
    'c_std=c99',
    'cpp_std=c++11',
    'warning_level=3',
    'buildtype=release',
    'b_ndebug=if-release',
  ])

kdrt_major = meson.project_version().split('.')[0]
cc = meson.get_compiler('c')

add_project_arguments(cc.get_supported_arguments([
  '-D_GNU_SOURCE',
  '-Wshadow', '-Wstrict-prototypes', '-Wmissing-prototypes', '-Wno-unused-parameter',
  '-fno-math-errno',
]), language: 'c')

m_dep = cc.find_library('m', required: false)
thread_dep = dependency('threads')
openmp_dep = dependency('openmp')
cglm_dep = dependency('cglm')
zlib_dep = dependency('zlib')
xxhash_dep = dependency('libxxhash')
stb_dep = dependency('stb', required: false)
if not stb_dep.found()
  stb_dep = declare_dependency(include_directories: include_directories('/usr/include/stb'))
endif

inc_public = include_directories('include')
inc_lib = include_directories('lib')

subdir('lib')

if get_option('tools')
  subdir('tools')
endif
if get_option('tests')
  subdir('tests')
endif
