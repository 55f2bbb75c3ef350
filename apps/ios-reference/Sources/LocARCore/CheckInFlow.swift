// The phone-side check-in flow, mirroring locar.checkin_flow (pinned by TestVectors/checkin.json).
import Foundation

public enum FlowState: String, Codable {
    case idle = "idle"
    case goToTag = "go_to_tag"
    case submitting = "submitting"
    case checkedIn = "checked_in"
}

public enum FlowAction: String, Codable {
    case showInstruction = "show_instruction"
    case submitCheckIn = "submit_check_in"
    case showAccepted = "show_accepted"
    case showRejected = "show_rejected"
    case roundOver = "round_over"
}

public enum FlowEvent: Equatable {
    case roundOpened(roundId: String, instruction: String, deadlineS: Double)
    case tagSeen(t: Double, tagId: Int, confidence: Double)
    case tagLost(t: Double)
    case submitResult(accepted: Bool, reason: String)
    case roundClosed(roundId: String)
    case tick(t: Double)
    case unknown
}

public struct FlowConfig: Equatable {
    public var minConfidence: Double = 0.8
    public var holdS: Double = 1.0
    public init(minConfidence: Double = 0.8, holdS: Double = 1.0) { self.minConfidence = minConfidence; self.holdS = holdS }
}

public struct CheckInFlow: Equatable {
    public var state: FlowState = .idle
    public var roundId = ""
    public var instruction = ""
    public var deadlineS = 0.0
    public var tagId: Int? = nil
    public var seenSinceS: Double? = nil
    public var message = ""

    public init() {}

    /// Apply one event; returns the new flow and the actions the UI must perform.
    public func step(_ event: FlowEvent, config: FlowConfig = FlowConfig()) -> (CheckInFlow, [FlowAction]) {
        if case let .roundOpened(roundId, instruction, deadline) = event {
            var fresh = CheckInFlow()
            fresh.state = .goToTag; fresh.roundId = roundId; fresh.instruction = instruction; fresh.deadlineS = deadline
            return (fresh, [.showInstruction])
        }
        if state == .idle { return (self, []) }
        if case let .roundClosed(roundId) = event, roundId == self.roundId {
            var over = CheckInFlow(); over.message = "round closed"
            return (over, [.roundOver])
        }
        let eventTime: Double?
        switch event {
        case let .tick(t), let .tagLost(t): eventTime = t
        case let .tagSeen(t, _, _): eventTime = t
        default: eventTime = nil
        }
        if let t = eventTime, t > deadlineS {
            var over = CheckInFlow(); over.message = "round timed out"
            return (over, [.roundOver])
        }
        var next = self
        switch (state, event) {
        case let (.goToTag, .tagSeen(t, tagId, confidence)):
            if confidence < config.minConfidence {
                next.tagId = nil; next.seenSinceS = nil
                return (next, [])
            }
            if next.tagId != tagId || next.seenSinceS == nil { next.tagId = tagId; next.seenSinceS = t }
            if let since = next.seenSinceS, t - since >= config.holdS {
                next.state = .submitting
                return (next, [.submitCheckIn])
            }
            return (next, [])
        case (.goToTag, .tagLost):
            next.tagId = nil; next.seenSinceS = nil
            return (next, [])
        case let (.submitting, .submitResult(accepted, reason)):
            if accepted {
                next.state = .checkedIn; next.message = "checked in"
                return (next, [.showAccepted])
            }
            next.state = .goToTag; next.tagId = nil; next.seenSinceS = nil; next.message = reason
            return (next, [.showRejected])
        default:
            return (self, [])
        }
    }
}
