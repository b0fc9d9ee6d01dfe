"""The hand descriptions we author, shipped as package data of ``handctl.urdf``.

``shadow_hand.urdf`` is what :func:`handctl.model.hand.shadow_description` loads (found with
``importlib.resources``, see :mod:`handctl.resources`); ``make_shadow_urdf.py`` generates it and
``README.md`` says where every figure comes from.
"""
