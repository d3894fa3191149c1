"""The digital twin: comparing simulation with the real robot, identifying its parameters."""
