"""The ``locar`` command line: a thin layer of argument parsing over typed library functions."""
