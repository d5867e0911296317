"""kinect-sim: a render-only replica of the world seen by a Kinect v1-like depth camera.

The logic (tessellation, the z-buffer rasterizer, the noise model, the calibration error, the frame
store) imports nothing of the bus and is usable on its own; :mod:`.camera` is the entry point for code
that just wants a depth image of a scene. :mod:`.service` is the thin bus adapter.
"""
