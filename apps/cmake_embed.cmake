# embed(<var> <file>): appends `inline constexpr const char* <var> = R"..."` to EMBEDDED.
function(photocharge_embed out_var name file)
  file(READ ${file} content)
  # Re-run the configure step when the embedded file changes (else the binary keeps the old text).
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${file})
  set(${out_var} "${${out_var}}inline constexpr const char* ${name} = R\"PCEMBED(${content})PCEMBED\";\n" PARENT_SCOPE)
endfunction()
