"""The ``truss-des`` command line (installed as ``truss_des.cli``): thin commands over the library."""
