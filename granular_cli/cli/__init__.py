"""The ``granmod`` command line: thin commands that parse, call one library function, render."""
