"""The landing policy: observation, action scaling, the ONNX actor and the baseline controller.

torch is never imported by the runtime modules of this package; only the training modules use it.
"""
