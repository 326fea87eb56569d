# Velodyne VLP-16 (Puck). Sensor facts only; the grid comes from the model file.
sensor: {name: vlp16, description: "Velodyne VLP-16, 16 beams, +15..-15 deg",
         beams: 16, vertical_fov_deg: [-15.0, 15.0], horizontal_fov_deg: 360.0,
         range_m: [0.8, 100.0], mount_height_m: 1.8}
