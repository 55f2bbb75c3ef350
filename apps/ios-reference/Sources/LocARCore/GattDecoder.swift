// Decoder of the GATT "location data" characteristic (stock PANS and LocAR-era firmware), mirroring
// locar.driver.gatt (pinned by TestVectors/gatt.json).
//
// byte 0 = type (0 position, 1 distances, 2 both); position = 3 x int32 LE mm + uint8 quality;
// distances = uint8 count, then per entry uint16 LE node id, int32 LE distance mm, uint8 quality.
import Foundation

public enum GattUUID {
    public static let locationService = "680c21d9-c946-4c1f-9c11-baa1c21329e7"
    public static let locationData = "003bbdf2-c634-4b3d-ab56-7ec889b89a37"
    public static let locationDataMode = "a02b947e-df97-4516-996a-1882521e0ead"
    public static let updateRate = "7bd47f30-5602-4389-b069-8305731308b6"
}

public struct GattDistance: Equatable {
    public var nodeAddress: UInt16
    public var distanceM: Double
    public var quality: UInt8
}

public struct LocationData: Equatable {
    public var positionM: (Double, Double, Double)?
    public var positionQuality: UInt8?
    public var distances: [GattDistance]

    public static func == (a: LocationData, b: LocationData) -> Bool {
        a.distances == b.distances && a.positionQuality == b.positionQuality
            && a.positionM.map { [$0.0, $0.1, $0.2] } == b.positionM.map { [$0.0, $0.1, $0.2] }
    }
}

public enum GattDecodeError: Error, Equatable {
    case empty
    case unknownType(UInt8)
    case truncated(String)
    case trailingBytes(Int)
}

public func decodeLocationData(_ bytes: [UInt8]) throws -> LocationData {
    guard let kind = bytes.first else { throw GattDecodeError.empty }
    guard kind <= 2 else { throw GattDecodeError.unknownType(kind) }
    var offset = 1
    func int32(_ at: Int) -> Int32 {
        Int32(bitPattern: UInt32(bytes[at]) | UInt32(bytes[at + 1]) << 8 | UInt32(bytes[at + 2]) << 16 | UInt32(bytes[at + 3]) << 24)
    }
    var position: (Double, Double, Double)? = nil
    var positionQuality: UInt8? = nil
    if kind == 0 || kind == 2 {
        guard bytes.count >= offset + 13 else { throw GattDecodeError.truncated("position block") }
        position = (Double(int32(offset)) / 1000, Double(int32(offset + 4)) / 1000, Double(int32(offset + 8)) / 1000)
        positionQuality = bytes[offset + 12]
        offset += 13
    }
    var distances: [GattDistance] = []
    if kind == 1 || kind == 2 {
        guard bytes.count >= offset + 1 else { throw GattDecodeError.truncated("distance count") }
        let count = Int(bytes[offset])
        offset += 1
        guard bytes.count >= offset + 7 * count else { throw GattDecodeError.truncated("distances block") }
        for _ in 0..<count {
            let node = UInt16(bytes[offset]) | UInt16(bytes[offset + 1]) << 8
            distances.append(GattDistance(nodeAddress: node, distanceM: Double(int32(offset + 2)) / 1000, quality: bytes[offset + 6]))
            offset += 7
        }
    }
    guard offset == bytes.count else { throw GattDecodeError.trailingBytes(bytes.count - offset) }
    return LocationData(positionM: position, positionQuality: positionQuality, distances: distances)
}
