"""Plants behind the :class:`handctl.plant.Plant` boundary: MuJoCo and a geometric quasi-static one."""
