# Velodyne VLP-32C (Ultra Puck). Sensor facts only; the grid comes from the model file.
sensor: {name: vlp32, description: "Velodyne VLP-32C, 32 beams, +15..-25 deg",
         beams: 32, vertical_fov_deg: [-25.0, 15.0], horizontal_fov_deg: 360.0,
         range_m: [1.0, 200.0], mount_height_m: 1.8}
