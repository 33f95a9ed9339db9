# Warning and sanitizer flags for the project's own targets (never global: embedding projects
# and third-party headers keep their own settings).
function(lfsrecon_target_flags target)
  target_compile_features(${target} PUBLIC cxx_std_20)
  set_target_properties(${target} PROPERTIES CXX_EXTENSIONS OFF)
  target_compile_options(${target} PRIVATE
    -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion -Werror
    # Bit-identical results across builds and thread counts: no fused multiply-add contraction.
    -ffp-contract=off)
  if(LFSRECON_SANITIZE)
    target_compile_options(${target} PRIVATE -fsanitize=${LFSRECON_SANITIZE} -fno-omit-frame-pointer
                           -fno-sanitize-recover=all)
    target_link_options(${target} PRIVATE -fsanitize=${LFSRECON_SANITIZE})
  endif()
endfunction()
