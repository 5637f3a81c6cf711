"""warpwear: wear and creep of the polyethylene inlay of a knee implant.

Units everywhere at the public interface: mm, N, MPa, s, deg.
"""

__version__ = "0.1.0"
