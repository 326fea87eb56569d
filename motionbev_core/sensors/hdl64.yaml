# Velodyne HDL-64E (KITTI / SemanticKITTI): the paper's grid.
sensor: {name: hdl64, description: "Velodyne HDL-64E, 64 beams, +2..-24.8 deg, as in SemanticKITTI"}
grid: {rho_min: 1.85, rho_max: 50.15, phi_min: -3.141592653589793, phi_max: 3.141592653589793,
       z_min: -4.0, z_max: 2.0, rho_bins: 480, phi_bins: 360, z_bins: 32, circular: true}
motion: {image: {rho_bins: 480, phi_bins: 360, range_min: 0.0, range_max: 60.0, z_min: -4.0, z_max: 2.0}}
