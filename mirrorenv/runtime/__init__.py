"""Layer 0, what every other layer runs on: the LLVM guard (``llvm``), Ctrl-C while the
command line starts (``startup``), memory refusals before work (``resources``) and the
one error type with its message builders (``errors``)."""
