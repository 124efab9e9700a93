camera: {driver: [sim]}
geometry:
  light_directions: [0, 0, 1, 0.5]
  light_names: "C1,,C3"
modbus: {port: 70000, bind: 999.1.1.1, allow: [10.0.0.0/33]}
