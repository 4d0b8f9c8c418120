# Command-line tools: thin main()s over the public header only.
foreach t : ['kdbuild', 'kdrender']
  exe = executable(t, [t + '.c', 'cli.c'],
    dependencies: [kdrt_dep, m_dep, stb_dep],
    install: true)
  set_variable(t + '_exe', exe)
endforeach

# kdrender-mpi (option 'mpi'): only when MPI is found.
if not get_option('mpi').disabled()
  subdir('mpi')
endif

# kdview: the interactive viewer, only with GLFW and OpenGL (option 'viewer').
glfw_dep = dependency('glfw3', required: get_option('viewer'))
gl_dep = dependency('gl', required: get_option('viewer'))
if glfw_dep.found() and gl_dep.found() and not get_option('viewer').disabled()
  kdview_exe = executable('kdview', ['kdview.c', 'cli.c'],
    dependencies: [kdrt_dep, m_dep, thread_dep, glfw_dep, gl_dep],
    install: true)
endif
