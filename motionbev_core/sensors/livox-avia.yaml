# Livox Avia: 70.4 x 77.2 deg non-repetitive forward FoV. Sensor facts only; the grid comes from
# the model file (a full-circle model sees the Avia's points in its forward sector).
sensor: {name: livox-avia, description: "Livox Avia, 70.4 deg horizontal FoV, non-repetitive scan",
         beams: 6, vertical_fov_deg: [-38.6, 38.6], horizontal_fov_deg: 70.4,
         range_m: [1.0, 190.0], mount_height_m: 1.6}
