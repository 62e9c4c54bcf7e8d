"""Data handling of the application: which data directory (``datadir``), downloading the public
datasets (``datasets`` with its ``manifest.toml``), and where caches live (``cache``)."""
