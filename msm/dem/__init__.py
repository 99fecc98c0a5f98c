"""The multi-sphere DEM: contact laws, kernels, time step, drops and scenes."""
