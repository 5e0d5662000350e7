"""regsym: nonlinear output regulation from symbolic models."""
__version__ = "0.1.0"
