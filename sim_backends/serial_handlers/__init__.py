"""pyserial URL handlers of the emulated devices (`serial.protocol_handler_packages` lists this package
once sim_backends.pty_server is imported): `lockstep://PATH`, a pty whose device answers in line."""
