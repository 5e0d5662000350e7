"""The ``regsym`` command line: one module per command group; parse, call the library, print."""
