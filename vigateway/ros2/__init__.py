"""Autoware's vehicle interface over ROS 2's DDS, with no ROS installation (the ``ros2`` extra).

:mod:`~vigateway.ros2.msgs` holds the message types, :mod:`~vigateway.ros2.convert` every
translation to and from :mod:`vigateway.messages`, :mod:`~vigateway.ros2.link` the topics and
the service. Nothing here is imported unless ``[ros2] enabled`` is set.
"""
