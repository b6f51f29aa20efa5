"""Shipped ONNX policies (package data). See docs/informed-prior.md for how each was made."""
