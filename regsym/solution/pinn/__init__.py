"""The PINN operator solver: a network (w, mu) -> sigma trained on the regulator equations."""
