"""The symbolic layer: a model file read and checked, the regulator equations derived from it,
the code generated from them and its loader."""
