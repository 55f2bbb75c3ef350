// Pairs with the MDEK1001 over CoreBluetooth: the PANS / LocAR GATT location-data characteristic in
// "distances" mode; decoded with LocARCore.decodeLocationData (the same encoding as the SDK's driver).
import CoreBluetooth
import Foundation
import LocARCore

final class BoardLink: NSObject, CBCentralManagerDelegate, CBPeripheralDelegate {
    enum State: String { case off, scanning, connecting, streaming, disconnected }

    var onDistances: (([GattDistance], Double) -> Void)?
    var onState: ((State) -> Void)?
    private(set) var decodeErrors = 0
    private var central: CBCentralManager!
    private var board: CBPeripheral?
    private let service = CBUUID(string: GattUUID.locationService)
    private let dataChar = CBUUID(string: GattUUID.locationData)
    private let modeChar = CBUUID(string: GattUUID.locationDataMode)
    /// UWB short address of the paired board, once known (peers identify it by it).
    private(set) var boardName: String?

    func start() {
        central = CBCentralManager(delegate: self, queue: .main)
    }

    func centralManagerDidUpdateState(_ central: CBCentralManager) {
        guard central.state == .poweredOn else { onState?(.off); return }
        onState?(.scanning)
        central.scanForPeripherals(withServices: [service], options: nil)
    }

    func centralManager(_ central: CBCentralManager, didDiscover peripheral: CBPeripheral,
                        advertisementData: [String: Any], rssi RSSI: NSNumber) {
        // The strongest board in range is the one attached to this device.
        guard RSSI.intValue > -60 else { return }
        central.stopScan()
        board = peripheral
        boardName = peripheral.name
        onState?(.connecting)
        central.connect(peripheral)
    }

    func centralManager(_ central: CBCentralManager, didConnect peripheral: CBPeripheral) {
        peripheral.delegate = self
        peripheral.discoverServices([service])
    }

    func centralManager(_ central: CBCentralManager, didDisconnectPeripheral peripheral: CBPeripheral, error: Error?) {
        onState?(.disconnected)
        // Reconnect: CoreBluetooth keeps a pending connect until the board is back in range.
        central.connect(peripheral)
    }

    func peripheral(_ peripheral: CBPeripheral, didDiscoverServices error: Error?) {
        guard let s = peripheral.services?.first(where: { $0.uuid == service }) else { return }
        peripheral.discoverCharacteristics([dataChar, modeChar], for: s)
    }

    func peripheral(_ peripheral: CBPeripheral, didDiscoverCharacteristicsFor service: CBService, error: Error?) {
        for c in service.characteristics ?? [] {
            if c.uuid == modeChar { peripheral.writeValue(Data([1]), for: c, type: .withResponse) }  // distances
            if c.uuid == dataChar { peripheral.setNotifyValue(true, for: c) }
        }
        onState?(.streaming)
    }

    func peripheral(_ peripheral: CBPeripheral, didUpdateValueFor characteristic: CBCharacteristic, error: Error?) {
        guard characteristic.uuid == dataChar, let value = characteristic.value else { return }
        do {
            let data = try decodeLocationData([UInt8](value))
            onDistances?(data.distances, Date().timeIntervalSince1970)
        } catch {
            decodeErrors += 1  // a malformed notification is dropped and counted, never fatal
        }
    }
}
