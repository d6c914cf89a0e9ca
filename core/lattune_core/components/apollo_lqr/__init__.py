"""Apollo's lateral LQR controller (``LatController``, forward gear), ported from its C++."""
