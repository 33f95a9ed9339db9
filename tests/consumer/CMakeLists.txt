# A tiny downstream project: proves the installed package works with find_package(CONFIG).
cmake_minimum_required(VERSION 3.25)
project(lfsrecon_consumer LANGUAGES CXX)
find_package(lfsrecon CONFIG REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE lfsrecon::lfsrecon)
