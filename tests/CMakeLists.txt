# One GoogleTest executable per tests/test_<stage>.cpp, mirroring the library's stages.
find_package(GTest REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
include(GoogleTest)

add_library(lfsrecon_test_helpers INTERFACE)
target_include_directories(lfsrecon_test_helpers INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})

file(GLOB LFSRECON_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
foreach(src ${LFSRECON_TEST_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  lfsrecon_target_flags(${name})
  target_link_libraries(${name} PRIVATE lfsrecon::lfsrecon lfsrecon_test_helpers GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    LFSRECON_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
    LFSRECON_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    LFSRECON_CLI_PATH="$<$<TARGET_EXISTS:lfsrecon_cli>:$<TARGET_FILE:lfsrecon_cli>>")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endforeach()

# The CLI tests drive the built binary.
foreach(cli_test test_cli test_cli_batch)
  if(TARGET lfsrecon_cli AND TARGET ${cli_test})
    add_dependencies(${cli_test} lfsrecon_cli)
    target_link_libraries(${cli_test} PRIVATE nlohmann_json::nlohmann_json)
  elseif(TARGET ${cli_test})
    set_target_properties(${cli_test} PROPERTIES EXCLUDE_FROM_ALL ON)
  endif()
endforeach()

# The installed package works for a downstream find_package(lfsrecon CONFIG REQUIRED) user.
# Skipped in sanitizer builds: the consumer is built without sanitizer runtimes.
if(NOT LFSRECON_SANITIZE)
  add_test(NAME install_consumer
           COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${PROJECT_BINARY_DIR} -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/consumer
                   -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer_work -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer_test.cmake)
  set_tests_properties(install_consumer PROPERTIES TIMEOUT 600)
endif()
