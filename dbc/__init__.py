"""The project's DBC files, installed as the package ``vigateway.dbc``.

The top-level ``dbc/`` folder is their home in the source tree; the build maps it to
``vigateway.dbc`` (``[tool.setuptools.package-dir]``), and mappings name a file here as a
resource (``dbc = { resource = "vigateway_dbw.dbc" }``), read with :mod:`importlib.resources`.
"""
