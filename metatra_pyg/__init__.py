r"""metatra-pyg: domain-generalizing multi-agent trajectory prediction on
PyG."""
__version__ = '0.1.0'
