"""Secure deployments: ``episervo deploy init`` (docs/security.md).

- :mod:`.pki`: a certificate authority and one certificate per role;
- :mod:`.roles`: the roles, their rights, and the router's access control built from them;
- :mod:`.layout`: the files of a deployment folder (certificates, Zenoh configs, launch file).
"""

from .layout import Deployment, init_deployment
from .roles import ROLES, RoleRights, access_control

__all__ = ["ROLES", "Deployment", "RoleRights", "access_control", "init_deployment"]
