import Foundation

/// Where to connect and who this device is; edited in the iOS Settings app (Settings.bundle) or
/// passed as launch arguments (`-serverHost 192.168.1.10 -teamToken ...`) when run from Xcode.
struct AppSettings {
    var serverHost: String
    var serverPort: Int
    var groundTruthPort: Int
    var teamId: String
    var teamToken: String
    var nodeId: String
    var useTLS: Bool
    var estimateRateHz: Double
    /// Floors of the building the team is in; 0 = unknown (the server's default). Sent in the join so
    /// the filter knows, e.g., that everyone is on one floor (docs/protocol.md, `Site`).
    var buildingFloors: Int

    static func fromDefaults(_ d: UserDefaults = .standard) -> AppSettings {
        AppSettings(
            serverHost: d.string(forKey: "serverHost") ?? "localhost",
            serverPort: d.object(forKey: "serverPort") as? Int ?? 50051,
            groundTruthPort: d.object(forKey: "groundTruthPort") as? Int ?? 50052,
            teamId: d.string(forKey: "teamId") ?? "team-1",
            teamToken: d.string(forKey: "teamToken") ?? "",
            nodeId: d.string(forKey: "nodeId") ?? UIDeviceName.current,
            useTLS: d.bool(forKey: "useTLS"),
            estimateRateHz: d.object(forKey: "estimateRateHz") as? Double ?? 10,
            buildingFloors: max(0, d.object(forKey: "buildingFloors") as? Int ?? 0)
        )
    }
}

enum UIDeviceName {
    static var current: String { ProcessInfo.processInfo.hostName.replacingOccurrences(of: ".local", with: "") }
}
