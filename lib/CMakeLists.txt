# The library: one folder per pipeline stage under include/lfsrecon/ and src/.
file(GLOB_RECURSE LFSRECON_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
file(GLOB_RECURSE LFSRECON_HEADERS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/include/lfsrecon/*.hpp)

add_library(lfsrecon ${LFSRECON_SOURCES} ${LFSRECON_HEADERS})
add_library(lfsrecon::lfsrecon ALIAS lfsrecon)
lfsrecon_target_flags(lfsrecon)
target_include_directories(lfsrecon PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(lfsrecon PUBLIC Eigen3::Eigen TBB::tbb PRIVATE nanoflann::nanoflann)
set_target_properties(lfsrecon PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}
                                          POSITION_INDEPENDENT_CODE ON)

include(CMakePackageConfigHelpers)
install(TARGETS lfsrecon EXPORT lfsreconTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY include/lfsrecon DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(EXPORT lfsreconTargets NAMESPACE lfsrecon:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/lfsrecon)
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/lfsreconConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/lfsreconConfig.cmake INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/lfsrecon)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/lfsreconConfigVersion.cmake
  COMPATIBILITY SameMajorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/lfsreconConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/lfsreconConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/lfsrecon)
