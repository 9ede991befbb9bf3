"""The embedded C path: the MPC QP as generated or plain C (OSQP's code generation, QOCO's C
library), built with cmake and the system compiler, replayed through ctypes, and the CVXPY path's
worker side. Layer: codegen, just above bench (it may import controller, log and bench; bench
reaches it only through the path registry in ``bench/paths.py``)."""

__all__: list[str] = []
