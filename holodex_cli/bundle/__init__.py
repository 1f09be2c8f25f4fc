"""The policy bundle: its on-disk format and both of its writers.

``format``: layout, manifest and the hash check done at load (stdlib only; what the runtime
reads); ``encoder``: the encoder's files, shared by both writers; ``onnx_export``: torch ->
ONNX with an ONNX Runtime check; ``vinn``: the VINN bundle writer; ``bc``: the BC bundle writer.
Importing this package imports none of them.
"""
