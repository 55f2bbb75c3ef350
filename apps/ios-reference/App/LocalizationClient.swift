// gRPC client of `locar serve` (grpc-swift 1.x async API, code generated from proto/locar/v1 by
// scripts/generate-proto.sh). One bidirectional Session: join, then VIO + ranges up, estimates down.
import Foundation
import GRPC
import NIOCore
import NIOPosix

final class LocalizationClient {
    private let settings: AppSettings
    private let group = PlatformSupport.makeEventLoopGroup(loopCount: 1)
    private var channel: GRPCChannel?
    private var call: GRPCAsyncBidirectionalStreamingCall<Locar_V1_SessionRequest, Locar_V1_SessionResponse>?
    var onEstimates: ((Locar_V1_EstimateBatch) -> Void)?
    var onState: ((String) -> Void)?

    init(settings: AppSettings) { self.settings = settings }

    private func callOptions() -> CallOptions {
        CallOptions(customMetadata: ["authorization": "Bearer \(settings.teamToken)"])
    }

    func connect(intrinsics: Locar_V1_CameraIntrinsics?) async {
        var backoff: UInt64 = 500_000_000
        while !Task.isCancelled {
            do {
                let channel = try GRPCChannelPool.with(
                    target: .host(settings.serverHost, port: settings.serverPort),
                    transportSecurity: settings.useTLS ? .tls(.makeClientDefault(compatibleWith: group)) : .plaintext,
                    eventLoopGroup: group)
                self.channel = channel
                let client = Locar_V1_LocalizationServiceAsyncClient(channel: channel, defaultCallOptions: callOptions())
                let call = client.makeSessionCall()
                self.call = call
                var join = Locar_V1_SessionJoin()
                join.teamID = settings.teamId
                join.nodeID = settings.nodeId
                join.kind = .mobile
                join.estimateRateHz = settings.estimateRateHz
                if settings.buildingFloors > 0 {
                    var site = Locar_V1_Site()
                    site.floors = UInt32(settings.buildingFloors)
                    join.site = site
                }
                if let k = intrinsics { join.intrinsics = k }
                var first = Locar_V1_SessionRequest()
                first.join = join
                try await call.requestStream.send(first)
                onState?("joining")
                for try await response in call.responseStream {
                    switch response.message {
                    case .joined?: onState?("connected"); backoff = 500_000_000
                    case let .estimates(batch)?: onEstimates?(batch)
                    case let .notice(notice)?: onState?(notice.message)
                    case nil: break
                    }
                }
                onState?("server closed the session")
            } catch {
                onState?("reconnecting: \(error.localizedDescription)")
            }
            call = nil
            try? await Task.sleep(nanoseconds: backoff)
            backoff = min(backoff * 2, 10_000_000_000)
        }
    }

    func send(vio pose: VioPose) {
        guard let call else { return }
        var sample = Locar_V1_VioSample()
        sample.nodeID = settings.nodeId
        sample.timeS = pose.timeS
        sample.positionM = .with { $0.x = pose.position.x; $0.y = pose.position.y; $0.z = pose.position.z }
        sample.orientation = .with {
            $0.x = pose.orientation.imag.x; $0.y = pose.orientation.imag.y
            $0.z = pose.orientation.imag.z; $0.w = pose.orientation.real
        }
        sample.trackingState = pose.tracking
        var req = Locar_V1_SessionRequest()
        req.vio = sample
        Task { try? await call.requestStream.send(req) }
    }

    func send(range peer: String, distanceM: Double, quality: Double, timeS: Double) {
        guard let call else { return }
        var r = Locar_V1_RangeSample()
        r.initiatorID = settings.nodeId
        r.responderID = peer
        r.distanceM = distanceM
        r.timeS = timeS
        r.quality = quality
        var req = Locar_V1_SessionRequest()
        req.range = r
        Task { try? await call.requestStream.send(req) }
    }
}

/// Check-ins and round updates from the ground-truth server.
final class GroundTruthClient {
    private let settings: AppSettings
    private let group = PlatformSupport.makeEventLoopGroup(loopCount: 1)
    private lazy var client: Locar_V1_GroundTruthServiceAsyncClient? = {
        guard let channel = try? GRPCChannelPool.with(
            target: .host(settings.serverHost, port: settings.groundTruthPort),
            transportSecurity: .plaintext, eventLoopGroup: group) else { return nil }
        return Locar_V1_GroundTruthServiceAsyncClient(
            channel: channel, defaultCallOptions: CallOptions(customMetadata: ["authorization": "Bearer \(settings.teamToken)"]))
    }()

    init(settings: AppSettings) { self.settings = settings }

    func watchRounds(_ onRound: @escaping (Locar_V1_CheckInRound) -> Void) async {
        guard let client else { return }
        var req = Locar_V1_WatchRoundsRequest()
        req.teamID = settings.teamId
        do {
            for try await update in client.watchRounds(req) { onRound(update.round) }
        } catch {
            // The banner shows no round; the model retries on the next app foregrounding.
        }
    }

    func checkIn(_ checkIn: Locar_V1_CheckIn) async -> Locar_V1_CheckInResponse? {
        guard let client else { return nil }
        var req = Locar_V1_CheckInRequest()
        req.teamID = settings.teamId
        req.checkIn = checkIn
        return try? await client.checkIn(req)
    }
}
