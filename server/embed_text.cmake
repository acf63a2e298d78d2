# cmake -DINPUT=FILE -DOUTPUT=FILE.cpp -DFUNCTION=NAME -P embed_text.cmake
# Writes a C++ source defining `std::string_view deformd::server::NAME()` returning FILE's text.
file(READ "${INPUT}" content)
string(FIND "${content}" ")deformd_embed\"" clash)
if(NOT clash EQUAL -1)
  message(FATAL_ERROR "${INPUT} contains the raw string delimiter")
endif()
file(WRITE "${OUTPUT}.tmp" "// Generated from ${INPUT} by embed_text.cmake.\n#include <string_view>\nnamespace deformd::server {\nstd::string_view ${FUNCTION}() {\n  static constexpr std::string_view text = R\"deformd_embed(${content})deformd_embed\";\n  return text;\n}\n}  // namespace deformd::server\n")
file(RENAME "${OUTPUT}.tmp" "${OUTPUT}")
