"""Simulated world and devices for episervo: scene, ideal camera, holonomic base, scenarios."""
