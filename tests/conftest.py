import jax

# float64 everywhere, as in the package (jilc also sets this on import).
jax.config.update("jax_enable_x64", True)
