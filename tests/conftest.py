import jax

# Tests run in float64; the library itself never touches jax.config at import.
jax.config.update("jax_enable_x64", True)
