# Ouster OS1-128. Sensor facts only; the grid comes from the model file.
sensor: {name: os1-128, description: "Ouster OS1-128, 128 beams, +22.5..-22.5 deg",
         beams: 128, vertical_fov_deg: [-22.5, 22.5], horizontal_fov_deg: 360.0,
         range_m: [0.5, 120.0], mount_height_m: 1.8}
