# locus_mpi: the learner ranks over MPI (mpi_collective.h, a training/ Collective; its header
# does not include mpi.h, and MPI's flags stay inside this library).
add_library(locus_mpi STATIC mpi_collective.cc)
locus_warnings(locus_mpi)
target_link_libraries(locus_mpi PUBLIC locus_common PRIVATE MPI::MPI_CXX)
