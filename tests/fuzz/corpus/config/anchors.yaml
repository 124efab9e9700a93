camera: &a {driver: sim}
strobe: *a
? [complex, key]
: 1
