# XcodeGen spec of the reference app: `xcodegen generate` writes LocAR.xcodeproj.
name: LocAR
options:
  bundleIdPrefix: org.locar
  deploymentTarget:
    iOS: "16.0"
packages:
  LocARCore:
    path: .
  GRPC:
    url: https://github.com/grpc/grpc-swift.git
    from: 1.23.0
  SwiftProtobuf:
    url: https://github.com/apple/swift-protobuf.git
    from: 1.28.0
targets:
  LocAR:
    type: application
    platform: iOS
    sources:
      - path: App
      - path: Generated
        optional: true
    settings:
      base:
        SWIFT_OBJC_BRIDGING_HEADER: App/LocAR-Bridging-Header.h
        INFOPLIST_FILE: App/Info.plist
        FRAMEWORK_SEARCH_PATHS: $(PROJECT_DIR)/Frameworks
        OTHER_LDFLAGS: -lc++
    dependencies:
      - package: LocARCore
      - package: GRPC
      - package: SwiftProtobuf
      - framework: Frameworks/opencv2.framework
        embed: false
    preBuildScripts:
      - name: Generate gRPC code from proto/locar/v1
        script: "${PROJECT_DIR}/scripts/generate-proto.sh"
        outputFiles:
          - $(PROJECT_DIR)/Generated/locar/v1/types.pb.swift
  LocARCoreTests:
    type: bundle.unit-test
    platform: iOS
    sources: [Tests/LocARCoreTests]
    dependencies:
      - package: LocARCore
