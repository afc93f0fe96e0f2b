"""cpast_studio: a small nerfstudio-compatible engine (configs, registry, data, trainer).

It knows nothing about any particular method: methods plug in through the
`nerfstudio.method_configs` entry-point group, exactly as nerfstudio plugins do.
"""
