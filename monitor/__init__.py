"""stabmon: real-time CAN-bus stability monitor for tire-excitation friction
estimation, and the vehicle-dynamics toolbox behind it.

Everything inside is SI (m, s, kg, N, Nm, rad, rad/s); conversion to km/h,
degrees or bar happens only at the CAN and plot edges.
"""

__version__ = "0.1.0"
