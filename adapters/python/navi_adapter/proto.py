"""The generated navi.v1 messages and service stubs, under short names.

    from navi_adapter.proto import env_pb2, eval_pb2, common_pb2
"""

from navi_adapter._gen.navi.v1 import common_pb2
from navi_adapter._gen.navi.v1 import environment_pb2 as env_pb2
from navi_adapter._gen.navi.v1 import environment_pb2_grpc as env_grpc
from navi_adapter._gen.navi.v1 import evaluator_pb2 as eval_pb2
from navi_adapter._gen.navi.v1 import evaluator_pb2_grpc as eval_grpc

__all__ = ["common_pb2", "env_pb2", "env_grpc", "eval_pb2", "eval_grpc"]
