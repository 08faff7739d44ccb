"""The camera service: frames from the camera twin or a real camera, and the pan mechanism."""
