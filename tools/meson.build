# Command-line tools: thin main()s over the public header only.
fs = import('fs')
foreach t : ['kdbuild', 'kdrender']
  if fs.exists(t + '.c')
    exe = executable(t, [t + '.c', 'cli.c'],
      dependencies: [kdrt_dep, m_dep, stb_dep],
      install: true)
    set_variable(t + '_exe', exe)
  endif
endforeach

# kdrender-mpi (option 'mpi'): only when MPI is found.
if not get_option('mpi').disabled()
  subdir('mpi')
endif
