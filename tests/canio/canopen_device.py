"""The EDS of a small CANopen acquisition device: three 16-bit acceleration inputs (CiA 401
analog inputs, 0x6401 sub 1-3), each with an 8-bit sample counter (0x2000 sub 1-3), sent in
TPDO1-3 (COB-IDs 0x180/0x280/0x380 + node ID); TPDO4 is configured invalid."""

from __future__ import annotations

from pathlib import Path


def _var(section: str, name: str, data_type: int, default: str, access: str = "ro") -> str:
    return (f"[{section}]\nParameterName={name}\nObjectType=0x7\nDataType=0x{data_type:04X}\n"
            f"AccessType={access}\nDefaultValue={default}\nPDOMapping=1\n\n")


def _record(index: int, name: str, subs: list[tuple[str, int, str]], object_type: int = 0x9) -> str:
    out = f"[{index:04X}]\nParameterName={name}\nObjectType=0x{object_type:X}\nSubNumber={len(subs)}\n\n"
    for k, (sub_name, data_type, default) in enumerate(subs):
        out += _var(f"{index:04X}sub{k}", sub_name, data_type, default, "rw")
    return out


def eds_text() -> str:
    u8, u32, i16 = 0x0005, 0x0007, 0x0003
    objects = [0x1000, 0x1018, *(0x1800 + n for n in range(4)), *(0x1A00 + n for n in range(4)), 0x2000, 0x6401]
    text = ("[FileInfo]\nFileName=accel3.eds\nFileVersion=1\nFileRevision=0\nEDSVersion=4.0\n\n"
            "[DeviceInfo]\nVendorName=Example\nProductName=Accel3\nBaudRate_500=1\nNrOfRXPDO=0\nNrOfTXPDO=4\n\n"
            f"[MandatoryObjects]\nSupportedObjects={len(objects)}\n"
            + "".join(f"{k + 1}=0x{o:04X}\n" for k, o in enumerate(objects)) + "\n")
    text += _var("1000", "Device type", u32, "0x00000191")
    text += _record(0x1018, "Identity", [("Number of entries", u8, "1"), ("Vendor-ID", u32, "0")])
    for n, base in enumerate((0x180, 0x280, 0x380, 0x480)):
        cob = f"$NODEID+0x{base:X}" if n < 3 else "0x80000480"
        text += _record(0x1800 + n, f"TPDO{n + 1} communication parameter",
                        [("Highest sub-index", u8, "2"), ("COB-ID", u32, cob), ("Transmission type", u8, "254")])
    for n in range(4):
        subs = [("Number of mapped objects", u8, "2" if n < 3 else "0"),
                ("Mapped object 1", u32, f"0x6401{n + 1:02X}10"), ("Mapped object 2", u32, f"0x2000{n + 1:02X}08")]
        text += _record(0x1A00 + n, f"TPDO{n + 1} mapping parameter", subs)
    text += _record(0x2000, "Sample counter", [("Number of entries", u8, "3"), ("Counter axle", u8, "0"),
                                                ("Counter bogie", u8, "0"), ("Counter body", u8, "0")], 0x8)
    text += _record(0x6401, "Read analog input 16 bit", [("Number of entries", u8, "3"),
                                                          ("Acceleration axle", i16, "0"),
                                                          ("Acceleration bogie", i16, "0"),
                                                          ("Acceleration body", i16, "0")], 0x8)
    return text


def write_eds(folder: Path) -> Path:
    path = folder / "accel3.eds"
    path.write_text(eds_text())
    return path
