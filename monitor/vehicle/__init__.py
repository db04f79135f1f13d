"""Vehicle models: parameters, 2-DoF and 5-DoF bicycle models, driveline.

params        VehicleParams, DrivelineParams, BrakeParams (config sections)
equations     the 5-DoF equations, shared by the numpy model and the compiled kernel
fivedof       FiveDofModel / FiveDofInputs (numpy, any TireModel)
kernel        numba batch integrator for Magic Formula tires
integrate     simulate_batch (ROS2-W fixed step, early stop), simulate_reference (solve_ivp)
twodof        TwoDofModel / TwoDofInputs (vy, r at constant speed, axle Fx as inputs)
axle_lateral  lateral axle force under a given Fx: linear, friction circle, any tire
driveline     engine torque, reflected inertia, brake torque from pressure
excitation    T, b_f -> axle torques / forces
"""
