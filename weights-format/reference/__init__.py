"""PyTorch reference implementations of the depthc ops and of the networks depthc runs.

Written from the published math (normalized convolution, Eldesokey et al.; the NCNN / NCNN-conf /
PNCNN architectures). They load the authors' state-dict tensor names. Used to compute fixture
expectations (in float64) and to check the goldens under ../shared/golden.
"""
