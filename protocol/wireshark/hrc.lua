-- Wireshark dissector for the hrc wire protocol v1 (protocol/SPEC.md).
--
-- FRAME (kind 1, 124 bytes) and CONTROL (kind 2, 16-byte header + msgpack map
-- + 8-byte trailer) datagrams on UDP port 47700 (preference "hrc.udp_port"),
-- plus a heuristic on the "HR" magic for any other UDP port.
--
-- Needs Wireshark >= 3.6 (Lua 5.2 API; also runs on Lua 5.3/5.4 builds).
--   wireshark -X lua_script:protocol/wireshark/hrc.lua capture.pcap
--   tshark -X lua_script:protocol/wireshark/hrc.lua -r capture.pcap -V
-- or copy it into the personal Lua plugins folder (Help > About > Folders).
--
-- Display-filter examples:
--   hrc.kind == 1 && hrc.frame.pressure.index > 200
--   hrc.frame.marker.thumb == 2          (thumb marker lost)
--   hrc.trailer.crc.status == 0          (bad CRC)
--   hrc.control.type == "subscribe"
--   hrc.control.key == "lease_ms"

local hrc = Proto("hrc", "HRC Human-Robot Collaboration Protocol")

local DEFAULT_PORT = 47700
local MAGIC = "HR"
local VERSION = 1
local KIND_FRAME, KIND_CONTROL = 1, 2
local FRAME_SIZE = 124
local FRAME_BODY = 116
local TRAILER_SIZE = 8
local CONTROL_HEADER = 16
local CONTROL_MAX_BODY = 1024
local MAX_STR, MAX_BIN, MAX_ITEMS, MAX_DEPTH = 256, 256, 64, 4
local STATUS_MAX_PARTS = 8 -- parts of one status answer (SPEC.md 5.3)

local FINGERS = { "thumb", "index", "middle", "ring", "pinky" }
local FINGER_TITLE = { "Thumb", "Index", "Middle", "Ring", "Pinky" }
local AXES = { "x", "y", "z" }

local KIND_NAMES = { [1] = "FRAME", [2] = "CONTROL" }
local TRAILER_KIND_NAMES = { [0] = "CRC-32", [1] = "MAC" }
local MARKER_NAMES = { [0] = "seen", [1] = "extrapolated", [2] = "lost", [3] = "invalid" }
local CRC_STATUS = { [0] = "Bad", [1] = "Good", [2] = "Unverified" }
local CRC_BAD, CRC_GOOD, CRC_UNVERIFIED = 0, 1, 2

---------------------------------------------------------------------------- fields

local F = {}
-- common header
F.magic = ProtoField.string("hrc.magic", "Magic")
F.version = ProtoField.uint8("hrc.version", "Version", base.DEC)
F.kind = ProtoField.uint8("hrc.kind", "Kind", base.DEC, KIND_NAMES)
F.trailer_kind = ProtoField.uint8("hrc.trailer_kind", "Trailer kind", base.DEC, TRAILER_KIND_NAMES)

-- FRAME
F.f_flags = ProtoField.uint8("hrc.frame.flags", "Flags", base.HEX)
F.f_flag_none = ProtoField.bool("hrc.frame.flags.mocap_none", "MOCAP_NONE (no mocap sample yet)", 8, nil, 0x01)
F.f_flag_stale = ProtoField.bool("hrc.frame.flags.mocap_stale", "MOCAP_STALE (mocap sample is stale)", 8, nil, 0x02)
F.f_flag_resync = ProtoField.bool("hrc.frame.flags.glove_resync", "GLOVE_RESYNC (glove framer resynchronised)", 8, nil, 0x04)
F.f_flag_rsvd = ProtoField.uint8("hrc.frame.flags.reserved", "Reserved flag bits", base.HEX, nil, 0xF8)
F.f_markers = ProtoField.uint16("hrc.frame.markers", "Marker states", base.HEX)
F.f_marker = {}
local MARKER_MASKS = { 0x0003, 0x000C, 0x0030, 0x00C0, 0x0300 }
for i, name in ipairs(FINGERS) do
    F.f_marker[i] = ProtoField.uint16("hrc.frame.marker." .. name, FINGER_TITLE[i] .. " marker",
        base.DEC, MARKER_NAMES, MARKER_MASKS[i])
end
F.f_markers_rsvd = ProtoField.uint16("hrc.frame.markers.reserved", "Reserved marker bits", base.HEX, nil, 0xFC00)
F.f_session = ProtoField.uint32("hrc.frame.session", "Session id", base.HEX_DEC)
F.f_seq = ProtoField.uint32("hrc.frame.seq", "Sequence", base.DEC)
F.f_t_send = ProtoField.uint64("hrc.frame.t_send_ns", "Send time (ns)", base.DEC)
F.f_t_glove = ProtoField.uint64("hrc.frame.t_glove_ns", "Glove time (ns)", base.DEC)
F.f_t_mocap = ProtoField.uint64("hrc.frame.t_mocap_ns", "Mocap time (ns)", base.DEC)
F.f_mocap_frame = ProtoField.uint32("hrc.frame.mocap_frame", "Mocap frame", base.DEC)
F.f_glove_counter = ProtoField.uint32("hrc.frame.glove_counter", "Glove counter", base.DEC)
F.f_pressures = ProtoField.bytes("hrc.frame.pressures", "Pressures")
F.f_pressure = {}
for i, name in ipairs(FINGERS) do
    F.f_pressure[i] = ProtoField.uint8("hrc.frame.pressure." .. name, FINGER_TITLE[i] .. " pressure", base.DEC)
end
F.f_glove_missed = ProtoField.uint8("hrc.frame.glove_missed", "Glove messages missed", base.DEC)
F.f_reserved = ProtoField.bytes("hrc.frame.reserved", "Reserved")
F.f_positions = ProtoField.bytes("hrc.frame.positions", "Fingertip positions (mm, table frame)")
F.f_pos = {}
F.f_pos_finger = {}
for i, name in ipairs(FINGERS) do
    F.f_pos_finger[i] = ProtoField.none("hrc.frame.pos." .. name, FINGER_TITLE[i] .. " fingertip")
    F.f_pos[i] = {}
    for a, axis in ipairs(AXES) do
        F.f_pos[i][a] = ProtoField.float("hrc.frame.pos." .. name .. "." .. axis,
            FINGER_TITLE[i] .. " " .. axis .. " (mm)")
    end
end

-- CONTROL
F.c_flags = ProtoField.uint8("hrc.control.flags", "Flags", base.HEX)
F.c_body_len = ProtoField.uint16("hrc.control.body_len", "Body length", base.DEC)
F.c_session = ProtoField.uint32("hrc.control.session", "Session id", base.HEX_DEC)
F.c_seq = ProtoField.uint32("hrc.control.seq", "Sequence", base.DEC)
F.c_body = ProtoField.bytes("hrc.control.body", "Body (msgpack)")
F.c_type = ProtoField.string("hrc.control.type", "Message type")
F.c_pair = ProtoField.string("hrc.control.pair", "Pair")
F.c_key = ProtoField.string("hrc.control.key", "Key")
F.c_value = ProtoField.string("hrc.control.value", "Value")
F.c_value_type = ProtoField.string("hrc.control.value_type", "Value type")
F.c_item = ProtoField.string("hrc.control.item", "Item")
-- typed fields for the known message fields (SPEC.md section 5)
local KNOWN = {
    lease_ms = { "uint", ProtoField.uint64("hrc.control.lease_ms", "Lease (ms)", base.DEC) },
    name = { "str", ProtoField.string("hrc.control.name", "Name") },
    software = { "str", ProtoField.string("hrc.control.software", "Software") },
    markers = { "strs", ProtoField.string("hrc.control.marker", "Marker") },
    units = { "str", ProtoField.string("hrc.control.units", "Units") },
    frame = { "str", ProtoField.string("hrc.control.frame", "Frame") },
    glove_profile = { "str", ProtoField.string("hrc.control.glove_profile", "Glove profile") },
    glove_rate_hz = { "num", ProtoField.double("hrc.control.glove_rate_hz", "Glove rate (Hz)") },
    mocap_source = { "str", ProtoField.string("hrc.control.mocap_source", "Mocap source") },
    mocap_rate_hz = { "num", ProtoField.double("hrc.control.mocap_rate_hz", "Mocap rate (Hz)") },
    id = { "uint", ProtoField.uint64("hrc.control.id", "Probe id", base.DEC) },
    t1_ns = { "uint", ProtoField.uint64("hrc.control.t1_ns", "t1: request sent (ns)", base.DEC) },
    t2_ns = { "uint", ProtoField.uint64("hrc.control.t2_ns", "t2: request received (ns)", base.DEC) },
    t3_ns = { "uint", ProtoField.uint64("hrc.control.t3_ns", "t3: reply sent (ns)", base.DEC) },
    uptime_s = { "num", ProtoField.double("hrc.control.uptime_s", "Uptime (s)") },
    counters = { "map", ProtoField.string("hrc.control.counter", "Counter") },
    -- status answers in numbered parts (SPEC.md 5.3)
    answer = { "uint", ProtoField.uint64("hrc.control.answer", "Status answer id", base.DEC) },
    part = { "uint", ProtoField.uint64("hrc.control.part", "Part", base.DEC) },
    parts = { "uint", ProtoField.uint64("hrc.control.parts", "Parts in the answer", base.DEC) },
    total = { "uint", ProtoField.uint64("hrc.control.total", "Counters in the answer", base.DEC) },
    reason = { "str", ProtoField.string("hrc.control.reason", "Reason") },
    -- explanation (robot -> listeners, docs/explanations.md)
    event = { "str", ProtoField.string("hrc.control.event", "Event") },
    t_s = { "num", ProtoField.double("hrc.control.t_s", "Time (s, glove clock)") },
    n = { "uint", ProtoField.uint64("hrc.control.n", "Record number", base.DEC) },
    decoder = { "str", ProtoField.string("hrc.control.decoder", "Decoder") },
    gesture = { "str", ProtoField.string("hrc.control.gesture", "Gesture") },
    prob = { "num", ProtoField.double("hrc.control.prob", "Probability") },
    history = { "nums", ProtoField.double("hrc.control.history", "Probability history") },
    parse = { "strs", ProtoField.string("hrc.control.parse", "Parse symbol") },
    next = { "nummap", ProtoField.string("hrc.control.next", "Next symbol") },
    action = { "str", ProtoField.string("hrc.control.action", "Action") },
    rejected = { "strs", ProtoField.string("hrc.control.rejected", "Rejected alternative") },
    pressure = { "nums", ProtoField.double("hrc.control.pressure", "Normalised pressure") },
    colour = { "strs", ProtoField.string("hrc.control.colour", "Pressure colour") },
}
-- message type -> { required fields }, { optional fields }
local MESSAGES = {
    subscribe = { { "lease_ms" }, { "name" } },
    unsubscribe = { {}, {} },
    hello = { { "software", "markers" },
        { "units", "frame", "glove_profile", "glove_rate_hz", "mocap_source", "mocap_rate_hz", "lease_ms" } },
    ping = { { "id", "t1_ns" }, {} },
    pong = { { "id", "t1_ns", "t2_ns", "t3_ns" }, {} },
    status_request = { {}, { "answer", "part" } },
    status = { { "uptime_s" }, { "counters", "answer", "part", "parts", "total" } },
    stop = { {}, { "reason" } },
    explanation = { { "event", "t_s", "n" },
        { "decoder", "gesture", "prob", "history", "parse", "next", "action", "reason", "rejected",
          "pressure", "colour" } },
}

-- trailer
F.trailer = ProtoField.bytes("hrc.trailer", "Trailer")
F.crc = ProtoField.uint32("hrc.trailer.crc", "CRC-32", base.HEX)
F.crc_status = ProtoField.uint8("hrc.trailer.crc.status", "CRC-32 status", base.DEC, CRC_STATUS)
F.crc_computed = ProtoField.uint32("hrc.trailer.crc.computed", "Computed CRC-32", base.HEX)
F.crc_pad = ProtoField.bytes("hrc.trailer.pad", "Padding")
F.mac = ProtoField.bytes("hrc.trailer.mac", "MAC")
F.key_id = ProtoField.uint8("hrc.trailer.key_id", "MAC key id", base.DEC)
F.mac_tag = ProtoField.bytes("hrc.trailer.mac.tag", "MAC tag (HMAC-SHA256, 56 bits)")

local flat = {}
local function collect(t)
    for _, v in pairs(t) do
        if type(v) == "table" then collect(v) else flat[#flat + 1] = v end
    end
end
collect(F)
for _, k in pairs(KNOWN) do flat[#flat + 1] = k[2] end
hrc.fields = flat

---------------------------------------------------------------------- expert info

local E = {
    bad_magic = ProtoExpert.new("hrc.bad_magic", "Bad magic (not \"HR\")", expert.group.MALFORMED, expert.severity.ERROR),
    bad_version = ProtoExpert.new("hrc.bad_version", "Unsupported protocol version (receivers reject it)", expert.group.PROTOCOL, expert.severity.ERROR),
    bad_kind = ProtoExpert.new("hrc.bad_kind", "Unknown datagram kind", expert.group.MALFORMED, expert.severity.ERROR),
    bad_length = ProtoExpert.new("hrc.bad_length", "Wrong datagram length", expert.group.MALFORMED, expert.severity.ERROR),
    bad_trailer_kind = ProtoExpert.new("hrc.bad_trailer_kind", "Unknown trailer kind", expert.group.PROTOCOL, expert.severity.ERROR),
    mac_unverified = ProtoExpert.new("hrc.mac_unverified", "MAC trailer not verified (no key)", expert.group.CHECKSUM, expert.severity.NOTE),
    bad_crc = ProtoExpert.new("hrc.bad_crc", "Bad CRC-32", expert.group.CHECKSUM, expert.severity.ERROR),
    bad_pad = ProtoExpert.new("hrc.bad_pad", "Trailer padding not zero", expert.group.CHECKSUM, expert.severity.ERROR),
    bad_flags = ProtoExpert.new("hrc.bad_flags", "Reserved flag bits set", expert.group.PROTOCOL, expert.severity.ERROR),
    bad_reserved = ProtoExpert.new("hrc.bad_reserved", "Reserved bytes not zero", expert.group.PROTOCOL, expert.severity.ERROR),
    bad_markers = ProtoExpert.new("hrc.bad_markers", "Invalid marker-state word", expert.group.PROTOCOL, expert.severity.ERROR),
    bad_position = ProtoExpert.new("hrc.bad_position", "Non-finite fingertip coordinate", expert.group.PROTOCOL, expert.severity.ERROR),
    bad_session = ProtoExpert.new("hrc.bad_session", "Session id 0 is reserved", expert.group.PROTOCOL, expert.severity.ERROR),
    oversized = ProtoExpert.new("hrc.oversized", "CONTROL body longer than 1024 bytes", expert.group.MALFORMED, expert.severity.ERROR),
    bad_msgpack = ProtoExpert.new("hrc.bad_msgpack", "Malformed or out-of-limits msgpack body", expert.group.MALFORMED, expert.severity.ERROR),
    too_deep = ProtoExpert.new("hrc.too_deep", "msgpack body nests deeper than 4", expert.group.MALFORMED, expert.severity.ERROR),
    bad_message_type = ProtoExpert.new("hrc.bad_message_type", "Unknown or missing CONTROL message type", expert.group.PROTOCOL, expert.severity.ERROR),
    missing_field = ProtoExpert.new("hrc.missing_field", "Required CONTROL field missing", expert.group.PROTOCOL, expert.severity.ERROR),
    bad_field = ProtoExpert.new("hrc.bad_field", "CONTROL field has the wrong type", expert.group.PROTOCOL, expert.severity.ERROR),
    unknown_key = ProtoExpert.new("hrc.unknown_key", "Unknown CONTROL key (ignored by receivers)", expert.group.PROTOCOL, expert.severity.NOTE),
}
local expert_list = {}
for _, v in pairs(E) do expert_list[#expert_list + 1] = v end
hrc.experts = expert_list

---------------------------------------------------------------------- preferences

hrc.prefs.udp_port = Pref.uint("UDP port", DEFAULT_PORT, "UDP port of the hrc human daemon (default 47700)")
hrc.prefs.verify_crc = Pref.bool("Verify CRC-32", true, "Check the CRC-32 trailer of every datagram")

------------------------------------------------------------ bit operations, CRC-32

-- Lua 5.2 has bit32, LuaJIT/5.1 builds "bit", Lua 5.3+ native operators.
local bxor, band, rshift
if bit32 then
    bxor, band, rshift = bit32.bxor, bit32.band, bit32.rshift
elseif bit then
    bxor, band, rshift = bit.bxor, bit.band, bit.rshift
else
    local chunk = load("return function(a, b) return a ~ b end, " ..
        "function(a, b) return a & b end, function(a, n) return a >> n end")
    bxor, band, rshift = chunk()
end
local TWO32 = 4294967296
local function u32(x) return x % TWO32 end

-- CRC-32/ISO-HDLC (zlib.crc32): reflected polynomial 0xEDB88320, init and xorout 0xFFFFFFFF.
local CRC_TABLE = {}
for i = 0, 255 do
    local c = i
    for _ = 1, 8 do
        if c % 2 == 1 then c = u32(bxor(0xEDB88320, rshift(c, 1))) else c = u32(rshift(c, 1)) end
    end
    CRC_TABLE[i] = c
end

local function crc32(tvb, offset, length)
    local bytes = tvb:range(offset, length):bytes()
    local crc = 0xFFFFFFFF
    for i = 0, length - 1 do
        local b = bytes:get_index(i)
        crc = u32(bxor(CRC_TABLE[u32(band(bxor(crc, b), 0xFF))], rshift(crc, 8)))
    end
    return u32(bxor(crc, 0xFFFFFFFF))
end

------------------------------------------------------------------------- trailer

-- Adds the trailer subtree; returns true when it verifies (or cannot be checked).
local function dissect_trailer(tvb, tree, body_len, trailer_kind)
    local tr = tvb:range(body_len, TRAILER_SIZE)
    local ttree = tree:add(F.trailer, tr)
    if trailer_kind == 1 then
        -- SPEC.md 4.2: key id byte + truncated HMAC; without the key it cannot be verified.
        ttree:add(F.mac, tr)
        ttree:add(F.key_id, tvb:range(body_len, 1))
        ttree:add(F.mac_tag, tvb:range(body_len + 1, TRAILER_SIZE - 1))
        ttree:add_proto_expert_info(E.mac_unverified)
        return true, "MAC key " .. tvb:range(body_len, 1):uint()
    end
    if trailer_kind ~= 0 then
        ttree:add_proto_expert_info(E.bad_trailer_kind)
        return false, "?"
    end
    local got = tvb:range(body_len, 4):le_uint()
    local crc_item = ttree:add_le(F.crc, tvb:range(body_len, 4))
    local pad = tvb:range(body_len + 4, 4)
    local pad_item = ttree:add(F.crc_pad, pad)
    local pad_ok = pad:le_uint() == 0
    if not pad_ok then pad_item:add_proto_expert_info(E.bad_pad) end
    if not hrc.prefs.verify_crc then
        ttree:add(F.crc_status, CRC_UNVERIFIED):set_generated()
        return true, "unverified"
    end
    local want = crc32(tvb, 0, body_len)
    ttree:add(F.crc_computed, want):set_generated()
    local ok = (got == want) and pad_ok
    local st = ttree:add(F.crc_status, ok and CRC_GOOD or CRC_BAD)
    st:set_generated()
    if got ~= want then
        crc_item:add_proto_expert_info(E.bad_crc,
            string.format("Bad CRC-32: 0x%08x, computed 0x%08x", got, want))
        crc_item:append_text(" [incorrect]")
    else
        crc_item:append_text(" [correct]")
    end
    ttree:append_text(ok and " (good)" or " (BAD)")
    return ok, ok and "good" or "BAD"
end

-------------------------------------------------------------------------- header

local function dissect_common(tvb, tree)
    local magic_item = tree:add(F.magic, tvb:range(0, 2))
    if tvb:range(0, 2):string() ~= MAGIC then magic_item:add_proto_expert_info(E.bad_magic) end
    local v_item = tree:add(F.version, tvb:range(2, 1))
    local version = tvb:range(2, 1):uint()
    if version ~= VERSION then
        v_item:add_proto_expert_info(E.bad_version,
            string.format("Version %d; this dissector speaks %d", version, VERSION))
    end
    tree:add(F.kind, tvb:range(3, 1))
    return version
end

local function add_trailer_kind(tvb, tree)
    local item = tree:add(F.trailer_kind, tvb:range(5, 1))
    local tk = tvb:range(5, 1):uint()
    if tk > 1 then item:add_proto_expert_info(E.bad_trailer_kind) end
    return tk
end

--------------------------------------------------------------------------- FRAME

local function is_finite(x) return x == x and x ~= math.huge and x ~= -math.huge end

local function dissect_frame(tvb, pinfo, tree)
    local len = tvb:len()
    if len ~= FRAME_SIZE then
        tree:add_proto_expert_info(E.bad_length,
            string.format("FRAME is %d bytes, expected %d", len, FRAME_SIZE))
        if len < FRAME_SIZE then
            pinfo.cols.info:set(string.format("FRAME (truncated, %d bytes)", len))
            return
        end
    end
    local flags = tvb:range(4, 1):uint()
    local fl = tree:add(F.f_flags, tvb:range(4, 1))
    fl:add(F.f_flag_none, tvb:range(4, 1))
    fl:add(F.f_flag_stale, tvb:range(4, 1))
    fl:add(F.f_flag_resync, tvb:range(4, 1))
    local rsvd = fl:add(F.f_flag_rsvd, tvb:range(4, 1))
    local names = {}
    if flags % 2 >= 1 then names[#names + 1] = "MOCAP_NONE" end
    if flags % 4 >= 2 then names[#names + 1] = "MOCAP_STALE" end
    if flags % 8 >= 4 then names[#names + 1] = "GLOVE_RESYNC" end
    if #names > 0 then fl:append_text(" (" .. table.concat(names, ", ") .. ")") end
    if flags >= 8 then rsvd:add_proto_expert_info(E.bad_flags) end

    local tk = add_trailer_kind(tvb, tree)

    local word = tvb:range(6, 2):le_uint()
    local mk = tree:add_le(F.f_markers, tvb:range(6, 2))
    local states = {}
    local bad_marker = false
    for i = 1, 5 do
        local s = math.floor(word / 4 ^ (i - 1)) % 4
        local item = mk:add_le(F.f_marker[i], tvb:range(6, 2))
        states[i] = MARKER_NAMES[s]
        if s == 3 then
            item:add_proto_expert_info(E.bad_markers, FINGER_TITLE[i] .. " marker state 3 is invalid")
            bad_marker = true
        end
    end
    local mr = mk:add_le(F.f_markers_rsvd, tvb:range(6, 2))
    if word >= 1024 then
        mr:add_proto_expert_info(E.bad_markers, "Reserved marker bits set")
        bad_marker = true
    end
    mk:append_text(" (" .. table.concat(states, ", ") .. ")")

    local session = tvb:range(8, 4):le_uint()
    local s_item = tree:add_le(F.f_session, tvb:range(8, 4))
    if session == 0 then s_item:add_proto_expert_info(E.bad_session) end
    local seq = tvb:range(12, 4):le_uint()
    tree:add_le(F.f_seq, tvb:range(12, 4))
    tree:add_le(F.f_t_send, tvb:range(16, 8))
    tree:add_le(F.f_t_glove, tvb:range(24, 8))
    tree:add_le(F.f_t_mocap, tvb:range(32, 8))
    tree:add_le(F.f_mocap_frame, tvb:range(40, 4))
    tree:add_le(F.f_glove_counter, tvb:range(44, 4))

    local pr = tree:add(F.f_pressures, tvb:range(48, 5))
    local pvals = {}
    for i = 1, 5 do
        pr:add(F.f_pressure[i], tvb:range(47 + i, 1))
        pvals[i] = tostring(tvb:range(47 + i, 1):uint())
    end
    pr:set_text("Pressures: " .. table.concat(pvals, " "))
    tree:add(F.f_glove_missed, tvb:range(53, 1))
    local r_item = tree:add(F.f_reserved, tvb:range(54, 2))
    if tvb:range(54, 2):uint() ~= 0 then r_item:add_proto_expert_info(E.bad_reserved) end

    local ps = tree:add(F.f_positions, tvb:range(56, 60))
    ps:set_text("Fingertip positions (mm, table frame)")
    for i = 1, 5 do
        local off = 56 + 12 * (i - 1)
        local ft = ps:add(F.f_pos_finger[i], tvb:range(off, 12))
        local xyz = {}
        for a = 1, 3 do
            local r = tvb:range(off + 4 * (a - 1), 4)
            local v = r:le_float()
            local item = ft:add_le(F.f_pos[i][a], r)
            if not is_finite(v) then
                item:add_proto_expert_info(E.bad_position)
            end
            xyz[a] = string.format("%.3f", v)
        end
        ft:set_text(string.format("%s: (%s, %s, %s) mm [%s]", FINGER_TITLE[i], xyz[1], xyz[2],
            xyz[3], states[i]))
    end

    local crc_txt = "short"
    if len >= FRAME_SIZE then
        local _
        _, crc_txt = dissect_trailer(tvb, tree, FRAME_BODY, tk)
    end
    tree:append_text(string.format(", FRAME session 0x%08x seq %d", session, seq))
    pinfo.cols.info:set(string.format("FRAME session=0x%08x seq=%d P=[%s]%s crc=%s",
        session, seq, table.concat(pvals, ","), #names > 0 and (" " .. table.concat(names, "|")) or "",
        crc_txt))
end

------------------------------------------------------------------ msgpack decoder

-- A bounded msgpack decoder. decode(tvb, offset, stop, depth) returns
-- node, next_offset or nil, error. A node is { t = type, v = value, off, len }
-- where t is one of nil/bool/uint/int/float/str/bin/ext/array/map; arrays hold
-- { node, ... } and maps { { key_node, value_node }, ... }.
local function limit_error(what, n, lim)
    return string.format("%s of %d exceeds the limit %d", what, n, lim)
end

local decode

local function need(off, n, stop)
    return off + n <= stop
end

local function read_uint(tvb, off, n)
    if n == 8 then return tvb:range(off, 8):uint64() end
    return tvb:range(off, n):uint()
end

-- Strict UTF-8 check (no overlong forms, no surrogates, nothing above U+10FFFF),
-- as msgpack receivers decode str values.
local function valid_utf8(s)
    local i, n = 1, #s
    while i <= n do
        local c = s:byte(i)
        local extra, min
        if c < 0x80 then
            extra = 0
        elseif c >= 0xC2 and c <= 0xDF then
            extra, min = 1, 0x80
        elseif c >= 0xE0 and c <= 0xEF then
            extra, min = 2, 0x800
        elseif c >= 0xF0 and c <= 0xF4 then
            extra, min = 3, 0x10000
        else
            return false
        end
        if extra > 0 then
            if i + extra > n then return false end
            local cp = c % (2 ^ (6 - extra))
            for j = 1, extra do
                local cc = s:byte(i + j)
                if cc < 0x80 or cc > 0xBF then return false end
                cp = cp * 64 + (cc - 0x80)
            end
            if cp < min or cp > 0x10FFFF or (cp >= 0xD800 and cp <= 0xDFFF) then return false end
        end
        i = i + 1 + extra
    end
    return true
end

local function decode_str(tvb, start, hdr, n, stop, t)
    if not need(start + hdr, n, stop) then return nil, "truncated " .. t end
    local lim = (t == "str") and MAX_STR or MAX_BIN
    if n > lim then return nil, limit_error(t .. " length", n, lim) end
    local v
    if n == 0 then
        v = ""
    elseif t == "str" then
        v = tvb:range(start + hdr, n):raw()
        if not valid_utf8(v) then return nil, "str is not valid UTF-8" end
    else
        v = tvb:range(start + hdr, n):bytes():tohex()
    end
    return { t = t, v = v, off = start, len = hdr + n, data_off = start + hdr, data_len = n },
        start + hdr + n
end

local function decode_container(tvb, start, hdr, n, stop, depth, is_map)
    if n > MAX_ITEMS then
        return nil, limit_error(is_map and "map size" or "array size", n, MAX_ITEMS)
    end
    local off = start + hdr
    local items = {}
    for _ = 1, n do
        if is_map then
            local k, err = decode(tvb, off, stop, depth + 1)
            if not k then return nil, err end
            if k.t ~= "str" and k.t ~= "bin" then return nil, "map key is not a str" end
            local v
            v, err = decode(tvb, k.off + k.len, stop, depth + 1)
            if not v then return nil, err end
            items[#items + 1] = { k, v }
            off = v.off + v.len
        else
            local v, err = decode(tvb, off, stop, depth + 1)
            if not v then return nil, err end
            items[#items + 1] = v
            off = v.off + v.len
        end
    end
    return { t = is_map and "map" or "array", v = items, off = start, len = off - start, depth = depth }, off
end

-- msgpack types with a big-endian length after the type byte: { type, length size }
local MP_SIZED = {
    [0xc4] = { "bin", 1 }, [0xc5] = { "bin", 2 }, [0xc6] = { "bin", 4 },
    [0xd9] = { "str", 1 }, [0xda] = { "str", 2 }, [0xdb] = { "str", 4 },
    [0xdc] = { "array", 2 }, [0xdd] = { "array", 4 },
    [0xde] = { "map", 2 }, [0xdf] = { "map", 4 },
}
-- msgpack numbers with a fixed-size big-endian value: { type, value size }
local MP_FIXED = {
    [0xca] = { "float", 4 }, [0xcb] = { "float", 8 },
    [0xcc] = { "uint", 1 }, [0xcd] = { "uint", 2 }, [0xce] = { "uint", 4 }, [0xcf] = { "uint", 8 },
    [0xd0] = { "int", 1 }, [0xd1] = { "int", 2 }, [0xd2] = { "int", 4 }, [0xd3] = { "int", 8 },
}

decode = function(tvb, off, stop, depth)
    if off >= stop then return nil, "truncated body" end
    if depth > 64 then return nil, "nesting too deep to decode" end
    local b = tvb:range(off, 1):uint()
    if b <= 0x7f then return { t = "uint", v = b, off = off, len = 1 }, off + 1 end
    if b >= 0xe0 then return { t = "int", v = b - 256, off = off, len = 1 }, off + 1 end
    if b >= 0x80 and b <= 0x8f then return decode_container(tvb, off, 1, b - 0x80, stop, depth, true) end
    if b >= 0x90 and b <= 0x9f then return decode_container(tvb, off, 1, b - 0x90, stop, depth, false) end
    if b >= 0xa0 and b <= 0xbf then return decode_str(tvb, off, 1, b - 0xa0, stop, "str") end
    if b == 0xc0 then return { t = "nil", off = off, len = 1 }, off + 1 end
    if b == 0xc2 then return { t = "bool", v = false, off = off, len = 1 }, off + 1 end
    if b == 0xc3 then return { t = "bool", v = true, off = off, len = 1 }, off + 1 end
    if b == 0xc1 then return nil, "reserved byte 0xc1" end
    local s = MP_SIZED[b]
    if s then
        if not need(off + 1, s[2], stop) then return nil, "truncated length" end
        local n = tvb:range(off + 1, s[2]):uint()
        if s[1] == "bin" or s[1] == "str" then return decode_str(tvb, off, 1 + s[2], n, stop, s[1]) end
        return decode_container(tvb, off, 1 + s[2], n, stop, depth, s[1] == "map")
    end
    local f = MP_FIXED[b]
    if f then
        if not need(off + 1, f[2], stop) then return nil, "truncated " .. f[1] end
        local r = tvb:range(off + 1, f[2])
        local v
        if f[1] == "float" then
            v = r:float()
        elseif f[1] == "uint" then
            v = read_uint(tvb, off + 1, f[2])
        elseif f[2] == 8 then
            v = r:int64()
        else
            v = r:int()
        end
        -- a signed encoding of a non-negative value is still a non-negative integer
        local t = f[1]
        if t == "int" and tostring(v):sub(1, 1) ~= "-" then t = "uint" end
        return { t = t, v = v, off = off, len = 1 + f[2] }, off + 1 + f[2]
    end
    -- ext types are not allowed in v1 bodies
    return nil, string.format("ext type (0x%02x) not allowed", b)
end

-- Deepest level of a node (top-level map = 1, every value inside counts one more).
local function node_depth(node, d)
    local deepest = d
    if node.t == "map" then
        for _, kv in ipairs(node.v) do
            local x = node_depth(kv[2], d + 1)
            if x > deepest then deepest = x end
        end
    elseif node.t == "array" then
        for _, v in ipairs(node.v) do
            local x = node_depth(v, d + 1)
            if x > deepest then deepest = x end
        end
    end
    return deepest
end

local function fmt_float(x)
    if x ~= x then return "NaN" end
    if x == math.huge then return "Infinity" end
    if x == -math.huge then return "-Infinity" end
    for p = 15, 17 do
        local s = string.format("%." .. p .. "g", x)
        if tonumber(s) == x then
            if not s:find("[%.eEn]") then s = s .. ".0" end
            return s
        end
    end
    return string.format("%.17g", x)
end

local function quote(s)
    return '"' .. s:gsub('[%c"\\]', function(c) return string.format("\\u%04x", c:byte()) end) .. '"'
end

-- Render a node as text: JSON-like for containers, raw for top-level strings.
local function render(node, top)
    local t = node.t
    if t == "nil" then return "nil" end
    if t == "bool" then return node.v and "true" or "false" end
    if t == "uint" or t == "int" then return tostring(node.v) end
    if t == "float" then return fmt_float(node.v) end
    if t == "str" then return top and node.v or quote(node.v) end
    if t == "bin" then return "0x" .. node.v:lower() end
    if t == "array" then
        local parts = {}
        for _, v in ipairs(node.v) do parts[#parts + 1] = render(v, false) end
        return "[" .. table.concat(parts, ", ") .. "]"
    end
    if t == "map" then
        local parts = {}
        for _, kv in ipairs(node.v) do
            parts[#parts + 1] = render(kv[1], false) .. ": " .. render(kv[2], false)
        end
        return "{" .. table.concat(parts, ", ") .. "}"
    end
    return "?"
end

local function is_u64(node)
    return node.t == "uint"
end

local function to_uint64(v)
    if type(v) == "number" then return UInt64.new(v) end
    if type(v) == "userdata" and v.tonumber and tostring(v):sub(1, 1) ~= "-" then
        return UInt64.fromhex(v:tohex())
    end
    return v
end

-- Typed view of one known top-level field. Returns false when the type is wrong.
local function add_known(tree, tvb, key, node)
    local k = KNOWN[key]
    if not k then return true end
    local kind, field = k[1], k[2]
    local r = tvb:range(node.off, node.len)
    if kind == "uint" then
        if not is_u64(node) then return false end
        tree:add(field, r, to_uint64(node.v))
    elseif kind == "str" then
        if node.t ~= "str" then return false end
        tree:add(field, r, node.v)
    elseif kind == "num" then
        if node.t == "float" then
            tree:add(field, r, node.v)
        elseif node.t == "uint" or node.t == "int" then
            tree:add(field, r, tonumber(tostring(node.v)))
        else
            return false
        end
    elseif kind == "strs" then
        if node.t ~= "array" then return false end
        for _, v in ipairs(node.v) do
            if v.t ~= "str" then return false end
        end
        for _, v in ipairs(node.v) do
            tree:add(field, tvb:range(v.off, v.len), v.v)
        end
    elseif kind == "nums" then
        if node.t ~= "array" then return false end
        for _, v in ipairs(node.v) do
            if v.t == "float" then
                if not is_finite(v.v) then return false end
            elseif v.t ~= "uint" and v.t ~= "int" then
                return false
            end
        end
        for _, v in ipairs(node.v) do
            local x = v.t == "float" and v.v or tonumber(tostring(v.v))
            tree:add(field, tvb:range(v.off, v.len), x)
        end
    elseif kind == "nummap" then
        if node.t ~= "map" then return false end
        for _, kv in ipairs(node.v) do
            local vt = kv[2].t
            if kv[1].t ~= "str" or not (vt == "uint" or vt == "int" or vt == "float") then
                return false
            end
            if vt == "float" and not is_finite(kv[2].v) then return false end
        end
        for _, kv in ipairs(node.v) do
            tree:add(field, tvb:range(kv[1].off, kv[1].len + kv[2].len),
                kv[1].v .. " = " .. render(kv[2], true))
        end
    elseif kind == "map" then
        if node.t ~= "map" then return false end
        for _, kv in ipairs(node.v) do
            local vt = kv[2].t
            if kv[1].t ~= "str" or not (vt == "uint" or vt == "int" or vt == "float" or vt == "str" or vt == "bool") then
                return false
            end
        end
        for _, kv in ipairs(node.v) do
            tree:add(field, tvb:range(kv[1].off, kv[1].len + kv[2].len),
                kv[1].v .. " = " .. render(kv[2], true))
        end
    end
    return true
end

local function add_value_tree(tree, tvb, node)
    -- children of arrays/maps below the top level, for browsing
    if node.t == "array" then
        for i, v in ipairs(node.v) do
            local item = tree:add(F.c_item, tvb:range(v.off, v.len), render(v, true))
            item:prepend_text("[" .. (i - 1) .. "] ")
            add_value_tree(item, tvb, v)
        end
    elseif node.t == "map" then
        for _, kv in ipairs(node.v) do
            local item = tree:add(F.c_item, tvb:range(kv[1].off, kv[1].len + kv[2].len),
                render(kv[1], true) .. ": " .. render(kv[2], false))
            add_value_tree(item, tvb, kv[2])
        end
    end
end

-- status / status_request: part 1..parts, parts 1..STATUS_MAX_PARTS (SPEC.md 5.3).
-- Returns "part k/n of answer a" for the Info column of a split answer.
local function small_uint(node, default)
    if node == nil then return default end
    if node.t ~= "uint" then return nil end
    return tonumber(tostring(node.v))
end

local function check_parts(body_tree, type_name, present)
    if type_name ~= "status" and type_name ~= "status_request" then return nil end
    local part = small_uint(present["part"], 1)
    local parts = type_name == "status" and small_uint(present["parts"], 1) or STATUS_MAX_PARTS
    if part == nil or parts == nil then return nil end -- a wrong type: flagged above
    if parts < 1 or parts > STATUS_MAX_PARTS or part < 1 or part > parts then
        body_tree:add_proto_expert_info(E.bad_field, string.format(
            "%s part %d of %d: parts are numbered 1..parts, at most %d", type_name, part,
            type_name == "status" and parts or STATUS_MAX_PARTS, STATUS_MAX_PARTS))
        return nil
    end
    local a = present["answer"]
    local answer = (a and a.t == "uint") and tostring(a.v) or "0"
    if type_name == "status" and parts > 1 then
        return string.format("part %d/%d of answer %s", part, parts, answer)
    end
    if type_name == "status_request" and answer ~= "0" then
        return string.format("for part %d of answer %s", part, answer)
    end
    return nil
end

local function dissect_body(tvb, pinfo, tree, off, body_len)
    local stop = off + body_len
    local body_tree = tree:add(F.c_body, tvb:range(off, body_len))
    if body_len == 0 then
        body_tree:add_proto_expert_info(E.bad_msgpack, "Empty body")
        return "?"
    end
    local root, nxt = decode(tvb, off, stop, 1)
    if not root then
        body_tree:add_proto_expert_info(E.bad_msgpack, "msgpack: " .. nxt)
        return "?"
    end
    if nxt ~= stop then
        body_tree:add_proto_expert_info(E.bad_msgpack,
            string.format("%d trailing bytes after the msgpack object", stop - nxt))
    end
    if root.t ~= "map" then
        body_tree:add_proto_expert_info(E.bad_msgpack, "Body is a " .. root.t .. ", not a map")
        return "?"
    end
    if node_depth(root, 1) > MAX_DEPTH then
        body_tree:add_proto_expert_info(E.too_deep)
    end
    local present = {}
    local type_name
    for _, kv in ipairs(root.v) do
        if kv[1].t == "str" then present[kv[1].v] = kv[2] end
    end
    local tnode = present["type"]
    if tnode and tnode.t == "str" then
        type_name = tnode.v
        body_tree:add(F.c_type, tvb:range(tnode.off, tnode.len), type_name)
    end
    local spec = type_name and MESSAGES[type_name]
    if not spec then
        body_tree:add_proto_expert_info(E.bad_message_type,
            "Unknown or missing message type" .. (type_name and (" \"" .. type_name .. "\"") or ""))
    end
    body_tree:append_text(" (" .. (type_name or "?") .. ")")
    local allowed = {}
    if spec then
        for _, list in ipairs(spec) do
            for _, name in ipairs(list) do allowed[name] = true end
        end
    end
    local summary = {}
    for _, kv in ipairs(root.v) do
        local knode, vnode = kv[1], kv[2]
        local key = knode.t == "str" and knode.v or ("0x" .. knode.v)
        local text = render(vnode, true)
        local pair = body_tree:add(F.c_pair, tvb:range(knode.off, knode.len + vnode.len), key .. ": " .. text)
        pair:set_text(key .. ": " .. text)
        pair:add(F.c_key, tvb:range(knode.off, knode.len), key)
        pair:add(F.c_value, tvb:range(vnode.off, vnode.len), text)
        pair:add(F.c_value_type, tvb:range(vnode.off, vnode.len), vnode.t):set_generated()
        if key ~= "type" then
            if spec and allowed[key] then
                if not add_known(pair, tvb, key, vnode) then
                    pair:add_proto_expert_info(E.bad_field, string.format("%s.%s has the wrong type (%s)",
                        type_name, key, vnode.t))
                end
                if #summary < 3 then
                    summary[#summary + 1] = key .. "=" .. (#text > 24 and (text:sub(1, 21) .. "...") or text)
                end
            elseif spec then
                pair:add_proto_expert_info(E.unknown_key)
            end
            add_value_tree(pair, tvb, vnode)
        end
    end
    if spec then
        for _, name in ipairs(spec[1]) do
            if present[name] == nil then
                body_tree:add_proto_expert_info(E.missing_field, type_name .. "." .. name .. " is required")
            end
        end
    end
    local where = check_parts(body_tree, type_name, present)
    if where then return type_name .. " " .. where end
    return (type_name or "?") .. (#summary > 0 and (" " .. table.concat(summary, " ")) or "")
end

------------------------------------------------------------------------- CONTROL

local function dissect_control(tvb, pinfo, tree)
    local len = tvb:len()
    if len < CONTROL_HEADER + TRAILER_SIZE then
        tree:add_proto_expert_info(E.bad_length,
            string.format("CONTROL is %d bytes, at least %d needed", len, CONTROL_HEADER + TRAILER_SIZE))
        pinfo.cols.info:set(string.format("CONTROL (truncated, %d bytes)", len))
        return
    end
    local fl = tree:add(F.c_flags, tvb:range(4, 1))
    if tvb:range(4, 1):uint() ~= 0 then fl:add_proto_expert_info(E.bad_flags) end
    local tk = add_trailer_kind(tvb, tree)
    local body_len = tvb:range(6, 2):le_uint()
    local bl = tree:add_le(F.c_body_len, tvb:range(6, 2))
    local session = tvb:range(8, 4):le_uint()
    tree:add_le(F.c_session, tvb:range(8, 4))
    local seq = tvb:range(12, 4):le_uint()
    tree:add_le(F.c_seq, tvb:range(12, 4))
    tree:append_text(string.format(", CONTROL session 0x%08x seq %d", session, seq))
    if body_len > CONTROL_MAX_BODY then
        bl:add_proto_expert_info(E.oversized)
    end
    local expected = CONTROL_HEADER + body_len + TRAILER_SIZE
    if len ~= expected then
        bl:add_proto_expert_info(E.bad_length,
            string.format("Datagram is %d bytes, the header says %d", len, expected))
        pinfo.cols.info:set(string.format("CONTROL session=0x%08x seq=%d (bad length)", session, seq))
        return
    end
    local summary = dissect_body(tvb, pinfo, tree, CONTROL_HEADER, body_len)
    local _, crc_txt = dissect_trailer(tvb, tree, CONTROL_HEADER + body_len, tk)
    pinfo.cols.info:set(string.format("CONTROL %s session=0x%08x seq=%d crc=%s", summary, session, seq, crc_txt))
end

------------------------------------------------------------------------ top level

function hrc.dissector(tvb, pinfo, tree)
    local len = tvb:len()
    if len < 4 then return 0 end
    pinfo.cols.protocol = "HRC"
    local root = tree:add(hrc, tvb:range(0, len))
    dissect_common(tvb, root)
    local kind = tvb:range(3, 1):uint()
    if kind == KIND_FRAME then
        if len < 6 then
            root:add_proto_expert_info(E.bad_length)
            return len
        end
        dissect_frame(tvb, pinfo, root)
    elseif kind == KIND_CONTROL then
        dissect_control(tvb, pinfo, root)
    else
        root:add_proto_expert_info(E.bad_kind, string.format("Unknown kind %d", kind))
        pinfo.cols.info:set(string.format("Unknown kind %d", kind))
    end
    return len
end

local function heuristic(tvb, pinfo, tree)
    local len = tvb:len()
    if len < CONTROL_HEADER + TRAILER_SIZE then return false end
    if tvb:range(0, 2):string() ~= MAGIC then return false end
    local kind = tvb:range(3, 1):uint()
    if kind == KIND_FRAME then
        if len ~= FRAME_SIZE then return false end
    elseif kind == KIND_CONTROL then
        local body_len = tvb:range(6, 2):le_uint()
        if len ~= CONTROL_HEADER + body_len + TRAILER_SIZE then return false end
    else
        return false
    end
    hrc.dissector(tvb, pinfo, tree)
    return true
end

local udp_port_table = DissectorTable.get("udp.port")
local registered_port = hrc.prefs.udp_port
udp_port_table:add(registered_port, hrc)
hrc:register_heuristic("udp", heuristic)

function hrc.prefs_changed()
    if registered_port ~= hrc.prefs.udp_port then
        if registered_port ~= 0 then udp_port_table:remove(registered_port, hrc) end
        registered_port = hrc.prefs.udp_port
        if registered_port ~= 0 then udp_port_table:add(registered_port, hrc) end
    end
end
