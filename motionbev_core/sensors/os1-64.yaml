# Ouster OS1-64 (rev C and later). Sensor facts only; the grid comes from the model file.
sensor: {name: os1-64, description: "Ouster OS1-64, 64 beams, +22.5..-22.5 deg",
         beams: 64, vertical_fov_deg: [-22.5, 22.5], horizontal_fov_deg: 360.0,
         range_m: [0.5, 120.0], mount_height_m: 1.8}
