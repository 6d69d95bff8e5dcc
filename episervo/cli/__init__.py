"""The ``episervo`` command line (application layer)."""
