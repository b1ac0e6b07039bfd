"""The control and actuator blocks, one module each: Han's functions (``han``), tracking
differentiator (``td``), NLSEF and control laws (``nlsef``), ESO (``eso``), predictor
observer (``espo``), time-delay estimation (``tde``), Duhem hysteresis (``hysteresis``),
ring-buffer delays (``delay``), disturbances (``disturbance``), actuator limits
(``limiter``), the PID and Smith-predictor blocks (``pid``, ``smith``) and the small dense
linear algebra they share (``linalg``).  Each step function is compiled and inlined into the closed
loop.  Blocks import only numpy, scipy, numba and each other; they know nothing of plants,
scenarios or the simulator.
"""
