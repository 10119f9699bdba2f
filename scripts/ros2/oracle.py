#!/usr/bin/env python3
"""Independent fixtures for the agent's ROS 2 bridge (firmware_agent/src/robot/ros2).

Computed with `rosbags` (a pure-Python ROS 2 type system and CDR serialiser,
maintained apart from ROS and from this project), never with the Rust code:

- RIHS01 type hashes (REP-2011) of every message, service and action type the
  bridge uses, for ROS 2 Jazzy. rosbags hashes messages; services and actions
  are given to it as the messages rosidl derives from them (`<S>`,
  `<S>_Request`, `<S>_Response`, `<S>_Event`; `<A>`, `<A>_Goal`, ...,
  `<A>_SendGoal`, ...: rosidl_parser/definition.py), so the hash of a service
  or action type is rosbags' hash of that structure. Checked here against the
  hashes published in rmw_zenoh's design document (std_msgs/String,
  example_interfaces/AddTwoInts) and in another implementation's golden
  tests (example_interfaces/Fibonacci's action types): a mistake in that
  derivation fails the run.
- CDR bytes (little-endian, with the 4-byte encapsulation header) of one
  sample of every message the bridge writes or reads.
- rmw_zenoh entity GIDs (XXH3-128 of the liveliness token, low then high
  64 bits, little-endian) computed with the `xxhash` package (the C
  reference implementation), and both attachment forms packed from their
  description in rmw_zenoh's design document (`struct`), for one sample.

Run by scripts/ros2/fixtures.sh, which installs the pinned rosbags in a
virtual environment; the output is committed as
firmware_agent/tests/fixtures/ros2_jazzy.json and read by
firmware_agent/tests/ros2_wire.rs.
"""

import json
import struct as binary
import sys

import xxhash

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype

from importlib.metadata import version

ROSBAGS_VERSION = version('rosbags')

ts = get_typestore(Stores.ROS2_JAZZY)


def char_as_uint8():
    """rosidl_adapter turns a .msg `char` into the IDL `uint8` (its
    MSG_TYPE_TO_IDL table), so type descriptions, and their hashes, say uint8
    (service_msgs/ServiceEventInfo's `char[16] client_gid` is the one such
    field here). rosbags keeps `char`: map it the way rosidl does. Without
    this, the AddTwoInts hash below does not match the published one."""
    def fix(desc):
        kind, rest = desc
        if kind == Nodetype.BASE and rest[0] == 'char':
            return (kind, ('uint8', rest[1]))
        if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            return (kind, (fix(rest[0]), rest[1]))
        return desc
    for name, (consts, fields) in list(ts.fielddefs.items()):
        ts.fielddefs[name] = (consts, [(f, fix(d)) for f, d in fields])


char_as_uint8()


def msg(name, text):
    """Registers message `name` (pkg/msg/T) from .msg text."""
    ts.register(get_types_from_msg(text, name))


def struct(name, fields):
    """Registers a structure under any name (pkg/srv/T, pkg/action/T):
    rosbags' .msg parser only takes pkg/msg/T names, so derived service and
    action types are written field by field. A field is (name, type) with
    type 'pkg/kind/T' (nested), ('bounded', 'pkg/kind/T', n), or a base type
    name."""
    out = []
    for fname, spec in fields:
        if isinstance(spec, tuple) and spec[0] == 'bounded':
            out.append((fname, (Nodetype.SEQUENCE, ((Nodetype.NAME, spec[1]), spec[2]))))
        elif '/' in spec:
            out.append((fname, (Nodetype.NAME, spec)))
        else:
            out.append((fname, (Nodetype.BASE, (spec, 0))))
    ts.fielddefs[name] = ([], out)


def service(name, request, response):
    """rosidl's derived types of service `name` (pkg/srv/S or, for actions,
    pkg/action/A_SendGoal): request and response structures, the service
    event message and the service type itself."""
    req, rsp, evt = f'{name}_Request', f'{name}_Response', f'{name}_Event'
    struct(req, request)
    struct(rsp, response)
    struct(evt, [
        ('info', 'service_msgs/msg/ServiceEventInfo'),
        ('request', ('bounded', req, 1)),
        ('response', ('bounded', rsp, 1)),
    ])
    struct(name, [('request_message', req), ('response_message', rsp), ('event_message', evt)])


def action(name, goal, result, feedback):
    """rosidl's derived types of action `name` (pkg/action/A)."""
    for suffix, text in (('_Goal', goal), ('_Result', result), ('_Feedback', feedback)):
        parsed = get_types_from_msg(text, name.replace('/action/', '/msg/') + suffix)
        (_, (consts, fields)), = parsed.items()
        fixed = []
        for fname, desc in fields:
            fixed.append((fname, desc))
        ts.fielddefs[name + suffix] = (consts, fixed)
    uuid = 'unique_identifier_msgs/msg/UUID'
    service(f'{name}_SendGoal',
            [('goal_id', uuid), ('goal', f'{name}_Goal')],
            [('accepted', 'bool'), ('stamp', 'builtin_interfaces/msg/Time')])
    service(f'{name}_GetResult',
            [('goal_id', uuid)],
            [('status', 'int8'), ('result', f'{name}_Result')])
    struct(f'{name}_FeedbackMessage', [('goal_id', uuid), ('feedback', f'{name}_Feedback')])
    struct(name, [
        ('goal', f'{name}_Goal'),
        ('result', f'{name}_Result'),
        ('feedback', f'{name}_Feedback'),
        ('send_goal_service', f'{name}_SendGoal'),
        ('get_result_service', f'{name}_GetResult'),
        ('feedback_message', f'{name}_FeedbackMessage'),
    ])


# --- the derivation checked against published hashes --------------------------
service('example_interfaces/srv/AddTwoInts',
        [('a', 'int64'), ('b', 'int64')], [('sum', 'int64')])
action('example_interfaces/action/Fibonacci', 'int32 order\n', 'int32[] sequence\n',
       'int32[] sequence\n')
PUBLISHED = {
    # rmw_zenoh docs/design.md, key expression examples.
    'std_msgs/msg/String':
        'RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18',
    'example_interfaces/srv/AddTwoInts':
        'RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a',
    # Golden values of another, independent ROS 2 wire implementation (the
    # SwiftROS2Wire package's ActionWireTests): the action derivation.
    'example_interfaces/action/Fibonacci_SendGoal':
        'RIHS01_d1a57fb2a4afe8c21e34fb10db206f16ce6729b28531141472df92277c55b557',
    'example_interfaces/action/Fibonacci_GetResult':
        'RIHS01_1b0de0d5d29dc955d92f546706568428632771db13ec84c15ec1c1a59f424a57',
    'example_interfaces/action/Fibonacci_FeedbackMessage':
        'RIHS01_c1de71afd52e49a89c53d8262366884185bc0a02f78ce051c4e46b0a7fe59bb2',
}
for name, want in PUBLISHED.items():
    got = ts.hash_rihs01(name)
    if got != want:
        sys.exit(f'derivation check failed for {name}: {got} != {want}')

# --- the types the bridge uses -------------------------------------------------
# nav2_msgs/action/NavigateToPose as released for Jazzy (nav2 1.3.1 and later:
# the result carries error_code and error_msg; constants are not hashed).
action(
    'nav2_msgs/action/NavigateToPose',
    'geometry_msgs/PoseStamped pose\nstring behavior_tree\n',
    'uint16 NONE=0\nuint16 error_code\nstring error_msg\n',
    'geometry_msgs/PoseStamped current_pose\n'
    'builtin_interfaces/Duration navigation_time\n'
    'builtin_interfaces/Duration estimated_time_remaining\n'
    'int16 number_of_recoveries\nfloat32 distance_remaining\n',
)
service('action_msgs/srv/CancelGoal',
        [('goal_info', 'action_msgs/msg/GoalInfo')],
        [('return_code', 'int8'), ('goals_canceling', 'action_msgs/msg/GoalInfo')])
# CancelGoal's response holds a sequence of GoalInfo: fix the field kind.
consts, fields = ts.fielddefs['action_msgs/srv/CancelGoal_Response']
ts.fielddefs['action_msgs/srv/CancelGoal_Response'] = (consts, [
    fields[0],
    ('goals_canceling', (Nodetype.SEQUENCE, ((Nodetype.NAME, 'action_msgs/msg/GoalInfo'), 0))),
])

HASHED = [
    'geometry_msgs/msg/PoseStamped',
    'geometry_msgs/msg/PoseWithCovarianceStamped',
    'tf2_msgs/msg/TFMessage',
    'nav_msgs/msg/Odometry',
    'action_msgs/msg/GoalStatusArray',
    'action_msgs/srv/CancelGoal',
    'nav2_msgs/action/NavigateToPose_SendGoal',
    'nav2_msgs/action/NavigateToPose_GetResult',
    'nav2_msgs/action/NavigateToPose_FeedbackMessage',
]

# --- CDR samples -----------------------------------------------------------------
T = ts.types
Time = T['builtin_interfaces/msg/Time']
Duration = T['builtin_interfaces/msg/Duration']
Header = T['std_msgs/msg/Header']
Point = T['geometry_msgs/msg/Point']
Quaternion = T['geometry_msgs/msg/Quaternion']
Pose = T['geometry_msgs/msg/Pose']
PoseStamped = T['geometry_msgs/msg/PoseStamped']
Vector3 = T['geometry_msgs/msg/Vector3']
Transform = T['geometry_msgs/msg/Transform']
TransformStamped = T['geometry_msgs/msg/TransformStamped']
TFMessage = T['tf2_msgs/msg/TFMessage']
PoseWithCovariance = T['geometry_msgs/msg/PoseWithCovariance']
PoseWithCovarianceStamped = T['geometry_msgs/msg/PoseWithCovarianceStamped']
Twist = T['geometry_msgs/msg/Twist']
TwistWithCovariance = T['geometry_msgs/msg/TwistWithCovariance']
Odometry = T['nav_msgs/msg/Odometry']
UUID = T['unique_identifier_msgs/msg/UUID']
GoalInfo = T['action_msgs/msg/GoalInfo']
GoalStatus = T['action_msgs/msg/GoalStatus']
GoalStatusArray = T['action_msgs/msg/GoalStatusArray']

UID = np.array(range(0x10, 0x20), dtype=np.uint8)
UID2 = np.array(range(0xa0, 0xb0), dtype=np.uint8)
STAMP = Time(sec=1_700_000_123, nanosec=456_789_000)


def pose_stamped(frame, x, y, yaw_z, yaw_w):
    return PoseStamped(
        header=Header(stamp=STAMP, frame_id=frame),
        pose=Pose(position=Point(x=x, y=y, z=0.0),
                  orientation=Quaternion(x=0.0, y=0.0, z=yaw_z, w=yaw_w)),
    )


def tf(parent, child, x, y, z, w):
    return TransformStamped(
        header=Header(stamp=STAMP, frame_id=parent),
        child_frame_id=child,
        transform=Transform(translation=Vector3(x=x, y=y, z=0.0),
                            rotation=Quaternion(x=0.0, y=0.0, z=z, w=w)),
    )


# The Rust test builds the same values (ros2_wire.rs: `samples`).
SAMPLES = {
    'SendGoal_Request': ('nav2_msgs/action/NavigateToPose_SendGoal_Request', {
        'goal_id': UUID(uuid=UID),
        'goal': ('nav2_msgs/action/NavigateToPose_Goal', {
            'pose': pose_stamped('map', 12.5, -3.25, 0.38268343236508984, 0.9238795325112867),
            'behavior_tree': '',
        }),
    }),
    'SendGoal_Response': ('nav2_msgs/action/NavigateToPose_SendGoal_Response', {
        'accepted': True, 'stamp': STAMP,
    }),
    'GetResult_Request': ('nav2_msgs/action/NavigateToPose_GetResult_Request', {
        'goal_id': UUID(uuid=UID),
    }),
    'GetResult_Response': ('nav2_msgs/action/NavigateToPose_GetResult_Response', {
        'status': 4,
        'result': ('nav2_msgs/action/NavigateToPose_Result', {'error_code': 0, 'error_msg': ''}),
    }),
    'GetResult_Response_aborted': ('nav2_msgs/action/NavigateToPose_GetResult_Response', {
        'status': 6,
        'result': ('nav2_msgs/action/NavigateToPose_Result', {
            'error_code': 9000, 'error_msg': 'no valid path'}),
    }),
    'FeedbackMessage': ('nav2_msgs/action/NavigateToPose_FeedbackMessage', {
        'goal_id': UUID(uuid=UID),
        'feedback': ('nav2_msgs/action/NavigateToPose_Feedback', {
            'current_pose': pose_stamped('map', 1.5, 2.5, 0.0, 1.0),
            'navigation_time': Duration(sec=12, nanosec=500_000_000),
            'estimated_time_remaining': Duration(sec=3, nanosec=0),
            'number_of_recoveries': 1,
            'distance_remaining': 4.75,
        }),
    }),
    'CancelGoal_Request': ('action_msgs/srv/CancelGoal_Request', {
        'goal_info': GoalInfo(goal_id=UUID(uuid=UID), stamp=Time(sec=0, nanosec=0)),
    }),
    'CancelGoal_Response': ('action_msgs/srv/CancelGoal_Response', {
        'return_code': 0,
        'goals_canceling': [GoalInfo(goal_id=UUID(uuid=UID), stamp=STAMP)],
    }),
    'GoalStatusArray': ('action_msgs/msg/GoalStatusArray', {
        'status_list': [
            GoalStatus(goal_info=GoalInfo(goal_id=UUID(uuid=UID), stamp=STAMP), status=2),
            GoalStatus(goal_info=GoalInfo(goal_id=UUID(uuid=UID2), stamp=STAMP), status=4),
        ],
    }),
    'TFMessage': ('tf2_msgs/msg/TFMessage', {
        'transforms': [
            tf('map', 'odom', 1.5, -2.0, 0.09983341664682815, 0.9950041652780258),
            tf('odom', 'base_link', 10.25, 4.5, -0.479425538604203, 0.8775825618903728),
        ],
    }),
    'PoseStamped': ('geometry_msgs/msg/PoseStamped', {
        'header': Header(stamp=STAMP, frame_id='map'),
        'pose': Pose(position=Point(x=12.5, y=-3.25, z=0.0),
                     orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
    }),
    'PoseWithCovarianceStamped': ('geometry_msgs/msg/PoseWithCovarianceStamped', {
        'header': Header(stamp=STAMP, frame_id='map'),
        'pose': PoseWithCovariance(
            pose=Pose(position=Point(x=7.0, y=8.5, z=0.0),
                      orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
            covariance=np.array([0.25 if i in (0, 7) else 0.0 for i in range(36)],
                                dtype=np.float64)),
    }),
    'Odometry': ('nav_msgs/msg/Odometry', {
        'header': Header(stamp=STAMP, frame_id='odom'),
        'child_frame_id': 'base_link',
        'pose': PoseWithCovariance(
            pose=Pose(position=Point(x=10.25, y=4.5, z=0.0),
                      orientation=Quaternion(x=0.0, y=0.0, z=-0.479425538604203,
                                             w=0.8775825618903728)),
            covariance=np.zeros(36, dtype=np.float64)),
        'twist': TwistWithCovariance(
            twist=Twist(linear=Vector3(x=0.52, y=0.0, z=0.0),
                        angular=Vector3(x=0.0, y=0.0, z=0.1)),
            covariance=np.zeros(36, dtype=np.float64)),
    }),
}


# CDR does not depend on type names: rosbags generates classes for
# pkg/msg/T names only, so the derived service and action structures are
# registered again under msg-shaped names with the same fields, for
# serialisation.
MIRRORS = {
    'nav2_msgs/msg/NavigateToPose_Goal': 'geometry_msgs/PoseStamped pose\nstring behavior_tree\n',
    'nav2_msgs/msg/NavigateToPose_Result': 'uint16 error_code\nstring error_msg\n',
    'nav2_msgs/msg/NavigateToPose_Feedback':
        'geometry_msgs/PoseStamped current_pose\n'
        'builtin_interfaces/Duration navigation_time\n'
        'builtin_interfaces/Duration estimated_time_remaining\n'
        'int16 number_of_recoveries\nfloat32 distance_remaining\n',
    'nav2_msgs/msg/NavigateToPose_SendGoal_Request':
        'unique_identifier_msgs/UUID goal_id\nnav2_msgs/NavigateToPose_Goal goal\n',
    'nav2_msgs/msg/NavigateToPose_SendGoal_Response': 'bool accepted\nbuiltin_interfaces/Time stamp\n',
    'nav2_msgs/msg/NavigateToPose_GetResult_Request': 'unique_identifier_msgs/UUID goal_id\n',
    'nav2_msgs/msg/NavigateToPose_GetResult_Response':
        'int8 status\nnav2_msgs/NavigateToPose_Result result\n',
    'nav2_msgs/msg/NavigateToPose_FeedbackMessage':
        'unique_identifier_msgs/UUID goal_id\nnav2_msgs/NavigateToPose_Feedback feedback\n',
    'action_msgs/msg/CancelGoal_Request': 'action_msgs/GoalInfo goal_info\n',
    'action_msgs/msg/CancelGoal_Response': 'int8 return_code\naction_msgs/GoalInfo[] goals_canceling\n',
}
for name, text in MIRRORS.items():
    msg(name, text)
T = ts.types


def mirror(name):
    return name.replace('/action/', '/msg/').replace('/srv/', '/msg/')


def build(value):
    """Instantiates (typename, fields) pairs, nested ones included."""
    if isinstance(value, tuple) and len(value) == 2 and isinstance(value[0], str):
        name, fields = value
        return T[mirror(name)](**{k: build(v) for k, v in fields.items()})
    return value


out = {
    'generator': 'scripts/ros2/oracle.py',
    'rosbags': ROSBAGS_VERSION,
    'distro': 'jazzy',
    'published_hashes_checked': PUBLISHED,
    'type_hashes': {name: ts.hash_rihs01(name) for name in HASHED},
    'cdr': {},
}
for label, (typename, fields) in SAMPLES.items():
    value = build((typename, fields))
    out['cdr'][label] = bytes(ts.serialize_cdr(value, mirror(typename))).hex()

# rmw_zenoh docs/design.md's example subscription token, and its GID.
TOKEN = ('@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/'
         'std_msgs::msg::dds_::String_/'
         'RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,10:,:,:,,')
h = xxhash.xxh3_128_intdigest(TOKEN.encode())
gid = binary.pack('<QQ', h & (2**64 - 1), h >> 64)
out['gid'] = {'token': TOKEN, 'gid': gid.hex()}
# The attachment: i64 LE sequence number, i64 LE timestamp, the GID as a
# zenoh-ext sequence (LEB128 length 16, then 16 bytes); the older form
# puts a zenoh-ext string (LEB128 length, UTF-8) before each value.
SEQ, TS = 42, 1_700_000_000_123_456_789


def zstr(text):
    return bytes([len(text)]) + text.encode()


out['attachment'] = {
    'sequence_number': SEQ,
    'source_timestamp_ns': TS,
    'gid': gid.hex(),
    'compact': (binary.pack('<qq', SEQ, TS) + bytes([16]) + gid).hex(),
    'key_value': (zstr('sequence_number') + binary.pack('<q', SEQ)
                  + zstr('source_timestamp') + binary.pack('<q', TS)
                  + zstr('source_gid') + bytes([16]) + gid).hex(),
}
out['xxhash'] = version('xxhash')

json.dump(out, sys.stdout, indent=2, sort_keys=True)
print()
