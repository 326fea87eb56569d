# Ouster OS1-128: 128 beams, +-22.5 deg vertical FoV.
sensor: {name: os1-128, description: "Ouster OS1-128, 128 beams, +22.5..-22.5 deg"}
grid: {rho_min: 1.0, rho_max: 50.15, phi_min: -3.141592653589793, phi_max: 3.141592653589793,
       z_min: -4.0, z_max: 3.0, rho_bins: 480, phi_bins: 360, z_bins: 32, circular: true}
motion: {image: {rho_bins: 480, phi_bins: 360, range_min: 0.0, range_max: 60.0, z_min: -4.0, z_max: 3.0}}
