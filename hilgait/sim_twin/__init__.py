"""The PyBullet twin of the hub rig, and the virtual hardware it drives."""
