"""The methods this project registers (entry-point group `nerfstudio.method_configs`).

Only specifications are listed here; each method's config lives next to its code.
"""

from cpast_method.cpast_methods import cpast, cpast_fast
from cpast_method.neus_w_methods import neus, neus_facto, neus_w, neus_w_fast

__all__ = ["cpast", "cpast_fast", "neus", "neus_facto", "neus_w", "neus_w_fast"]
