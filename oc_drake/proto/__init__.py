"""The protobuf schemas of a run log (`oc_drake.proto.run_log`) and a proto3 wire encoder (`oc_drake.proto.wire`).

The run log's own messages (``oc_drake.RobotState``, ``oc_drake.ContactFlow``, ``oc_drake.Action``,
``oc_drake.MonitorDeviation``) are described by a ``FileDescriptorProto`` built at import time with
``google.protobuf.descriptor_pb2``: no generated ``_pb2`` code, so nothing ties the package to the
protoc that would have generated it. Foxglove's own messages (``foxglove.FrameTransforms``,
``foxglove.Log``) come from ``foxglove-schemas-protobuf``. Every schema goes into the MCAP file as
a serialized ``FileDescriptorSet``, so any reader decodes the file with what it carries.
"""
