"""The grid experiment: w1(0) x Omega cells, each a closed-loop run; its config, its cells'
validity, its output folder, the variant with Omega estimated online."""
