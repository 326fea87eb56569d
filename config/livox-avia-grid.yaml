# The paper's Livox grid (480 x 64 over the Avia's 70.4 deg, no ring padding), for training a
# Livox model (training config `runtime:`) or running the geometric baseline on it
# (`--config config/livox-avia-grid.yaml`). A model trained on it carries this grid in its file.
preset: livox-avia
grid: {rho_min: 1.0, rho_max: 50.15, phi_min: -0.6144, phi_max: 0.6144,
       z_min: -4.0, z_max: 2.0, rho_bins: 480, phi_bins: 64, z_bins: 32, circular: false}
motion: {image: {rho_bins: 480, phi_bins: 64, range_min: 0.0, range_max: 60.0, z_min: -4.0, z_max: 2.0, yaw_limit: 0.6144}}
