"""Vehicle models: parameters, 2-DoF and 5-DoF bicycle models, driveline."""
