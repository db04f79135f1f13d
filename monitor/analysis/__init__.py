"""Steady-state analysis.

steady_state  equilibria of the 2-DoF and (frozen-speed) 5-DoF models, eigenvalues
understeer    K_us, characteristic / critical speed, cornering stiffness under Fx
handling      axle characteristics and handling curve
newton        batched damped Newton
linearize     finite-difference Jacobians, eigenvalues
"""
