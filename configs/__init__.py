"""The committed configs, one YAML per env, shipped inside the package as psrl_jax.configs."""
