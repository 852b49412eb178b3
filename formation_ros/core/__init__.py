"""The pure core: models, control laws, geometry and metrics with numpy, no ROS."""
