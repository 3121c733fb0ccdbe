# embed(<var> <file>): appends `inline constexpr const char* <var> = R"..."` to EMBEDDED.
function(photocharge_embed out_var name file)
  file(READ ${file} content)
  set(${out_var} "${${out_var}}inline constexpr const char* ${name} = R\"PCEMBED(${content})PCEMBED\";\n" PARENT_SCOPE)
endfunction()
