#!/usr/bin/env bash
# Generates Swift messages and grpc-swift 1.x async clients from the repository's proto/locar/v1.
# Needs protoc, protoc-gen-swift and protoc-gen-grpc-swift on PATH
# (brew install protobuf swift-protobuf grpc-swift).
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
proto_root="$here/../../proto"
out="$here/Generated"
mkdir -p "$out"
protoc -I "$proto_root" \
  --swift_out="$out" --swift_opt=Visibility=Internal \
  --grpc-swift_out="$out" --grpc-swift_opt=Client=true,Server=false,Visibility=Internal \
  "$proto_root"/locar/v1/*.proto
