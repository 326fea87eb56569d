# Velodyne VLP-16 (Puck): 16 beams, +-15 deg, mounted low; sparse rings, so a shorter grid.
sensor: {name: vlp16, description: "Velodyne VLP-16, 16 beams, +15..-15 deg"}
grid: {rho_min: 1.0, rho_max: 40.0, phi_min: -3.141592653589793, phi_max: 3.141592653589793,
       z_min: -3.0, z_max: 3.0, rho_bins: 480, phi_bins: 360, z_bins: 32, circular: true}
motion: {image: {rho_bins: 480, phi_bins: 360, range_min: 0.0, range_max: 45.0, z_min: -3.0, z_max: 3.0}}
