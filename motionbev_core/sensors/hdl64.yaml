# Velodyne HDL-64E (KITTI / SemanticKITTI). A preset holds sensor facts only: the grid a network
# runs on comes from its model file (points outside it are unknown, label 255).
sensor: {name: hdl64, description: "Velodyne HDL-64E, 64 beams, +2..-24.8 deg, as in SemanticKITTI",
         beams: 64, vertical_fov_deg: [-24.8, 2.0], horizontal_fov_deg: 360.0,
         range_m: [1.0, 120.0], mount_height_m: 1.73}
