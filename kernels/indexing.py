"""Index helpers shared by the kernels."""

import warp as wp

#: ANDed into array indices known to be non-negative (vertex, face, joint and CSR positions).
#: Warp wraps a negative index Python-style, three extra instructions per access on the CPU;
#: the mask shows the compiler that no index needs it. On valid indices it changes nothing.
NON_NEGATIVE = wp.constant(0x7FFFFFFF)
