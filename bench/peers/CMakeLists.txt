# Peer reconstructions for the peers table (tools/peers_table.sh): one executable per peer, built
# only when its Debian package is installed (`tools/setup.sh --peers`), and never by default: the
# targets are EXCLUDE_FROM_ALL (PCL/Open3D/CGAL headers are heavy; build them with
# `ninja -C BUILD peers`). Without the packages this folder adds nothing to the build.
option(LFSRECON_BUILD_PEERS "Define the peer benchmark targets when CGAL/PCL/Open3D are installed" ON)
if(NOT LFSRECON_BUILD_PEERS)
  return()
endif()

find_package(CGAL 5.5 QUIET)
# PCL's CMake config drags in VTK, whose Debian config needs MPI's C targets and a C compiler; the
# five PCL modules GP3 needs are plain shared libraries, so they are looked up directly instead.
find_path(LFSRECON_PCL_INCLUDE_DIR pcl/surface/gp3.h PATH_SUFFIXES pcl-1.13)
set(lfsrecon_pcl_libs "")
foreach(lib pcl_common pcl_kdtree pcl_search pcl_features pcl_surface)
  find_library(LFSRECON_${lib}_LIBRARY ${lib})
  if(LFSRECON_${lib}_LIBRARY)
    list(APPEND lfsrecon_pcl_libs ${LFSRECON_${lib}_LIBRARY})
  else()
    set(LFSRECON_PCL_INCLUDE_DIR NOTFOUND)
  endif()
endforeach()
# Open3D's config rejects a "0.16" request for its 0.16.1 (exact-version policy): check by hand.
find_package(Open3D QUIET)
if(Open3D_FOUND AND Open3D_VERSION VERSION_LESS 0.16)
  set(Open3D_FOUND OFF)
endif()
find_package(OpenMP QUIET COMPONENTS CXX)

set(lfsrecon_peer_targets "")
function(lfsrecon_add_peer name)
  add_executable(${name} EXCLUDE_FROM_ALL ${CMAKE_CURRENT_SOURCE_DIR}/${name}.cpp)
  lfsrecon_target_flags(${name})
  target_link_libraries(${name} PRIVATE lfsrecon::lfsrecon ${ARGN})
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
  set(lfsrecon_peer_targets ${lfsrecon_peer_targets} ${name} PARENT_SCOPE)
endfunction()

if(CGAL_FOUND)
  lfsrecon_add_peer(peer_cgal_afsr CGAL::CGAL)
endif()
if(LFSRECON_PCL_INCLUDE_DIR AND OpenMP_CXX_FOUND)
  lfsrecon_add_peer(peer_pcl_gp3 ${lfsrecon_pcl_libs} OpenMP::OpenMP_CXX)
  # System includes: our warning flags stay on our own code.
  target_include_directories(peer_pcl_gp3 SYSTEM PRIVATE ${LFSRECON_PCL_INCLUDE_DIR})
endif()
if(Open3D_FOUND AND OpenMP_CXX_FOUND)
  lfsrecon_add_peer(peer_open3d_bpa Open3D::Open3D OpenMP::OpenMP_CXX)
endif()

if(lfsrecon_peer_targets)
  lfsrecon_add_peer(peers_mesh_compact)
  add_custom_target(peers DEPENDS ${lfsrecon_peer_targets})
  message(STATUS "lfsrecon peers (EXCLUDE_FROM_ALL, target 'peers'): ${lfsrecon_peer_targets}")
endif()
