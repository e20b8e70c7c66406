# Live mutants of ballplate_bag.bag_io that no test should kill, each with its reason
# (tools/mutation.py; docs/testing.md, "Mutation testing").
equivalent:
  ballplate_bag.bag_io.x__rewrite__mutmut_15: >-
    chunk_bytes dropped: McapFile's default is CHUNK_BYTES, the value passed
  ballplate_bag.bag_io.x__rewrite__mutmut_16: >-
    profile dropped: McapFile's default is "ros2", the value passed
  ballplate_bag.bag_io.x_repair__mutmut_19: >-
    strict=None: read_mcap only tests it for truth, and None is false like False
  ballplate_bag.bag_io.x_repair__mutmut_2[589]: >-
    zip without strict: contents is built from files one for one, the lengths are equal
  ballplate_bag.bag_io.x_repair__mutmut_53: >-
    definition None: repair's TopicInfo only feeds bag_metadata, which writes no definition
  ballplate_bag.bag_io.x_repair__mutmut_98: >-
    definition None: as above, for the topics without a message
  ballplate_bag.bag_io.x_repair__mutmut_64: >-
    a missing offered_qos_profiles read as None: parse_qos_yaml(None) is [] as for ""
  ballplate_bag.bag_io.x_repair__mutmut_66: >-
    as above (get without its default)
  ballplate_bag.bag_io.x_repair__mutmut_109: >-
    as above, for the topics without a message
  ballplate_bag.bag_io.x_repair__mutmut_111: >-
    as above, for the topics without a message
  ballplate_bag.bag_io.x_repair__mutmut_117: >-
    topics_by_name's values are never read after this loop; only its keys are, and
    they are the same
  ballplate_bag.bag_io.x_repair__mutmut_121: >-
    custom None when there is no metadata.yaml: bag_metadata writes `custom_data or {}`
  ballplate_bag.bag_io.x_repair__mutmut_126: >-
    custom None for unreadable metadata: as above
  ballplate_bag.bag_io.x_repair__mutmut_127: >-
    compression None: bag_metadata ignores its compression argument (MCAP compresses
    chunks itself; compression_format is always "")
  ballplate_bag.bag_io.x_repair__mutmut_134: >-
    compression None: as above
  ballplate_bag.bag_io.xǁBagWriterǁclose__mutmut_6: >-
    compression None: as above
  ballplate_bag.bag_io.x_open_bag__mutmut_64: >-
    a missing offered_qos_profiles read as None: parse_qos_yaml(None) is [] as for ""
  ballplate_bag.bag_io.x_open_bag__mutmut_66: >-
    as above (get without its default)
  ballplate_bag.bag_io.x_read_mcap__mutmut_71: >-
    the staged chunk content's path is never read; only its schemas, channels, messages
  ballplate_bag.bag_io.x__string__mutmut_13: >-
    the struct.error's text is never shown: read_mcap reports "malformed record after
    byte N" for any struct.error
  ballplate_bag.bag_io.x__split_index__mutmut_7: >-
    -2 for a file without a split number sorts like -1: before split 0 either way
  ballplate_bag.bag_io.x_write_metadata__mutmut_*: >-
    sort_keys, default_flow_style and width change only the layout of the text: the
    file loads to the same mapping (rosbag2's yaml-cpp, rosbags and open_bag read
    by key), and block style stays the default of yaml.safe_dump
  ballplate_bag.bag_io.xǁBagWriterǁ__init____mutmut_2[123]: >-
    _writer, _stream and _channels are set again by _open_file before __init__ returns
  ballplate_bag.bag_io.xǁBagWriterǁ_open_file__mutmut_17: >-
    profile dropped: McapFile's default is "ros2", the value passed
  ballplate_bag.bag_io.xǁBagWriterǁ_write_run__mutmut_1[13]: >-
    sequences as float64: counts below 2**53 are exact, and the record head casts them
    to uint32 as before
  ballplate_bag.bag_io.xǁBagWriterǁwrite_batch__mutmut_[35]: >-
    indices without int64: any integer array (and a list of ints, int64) gives the same
    np.unique and == masks
  ballplate_bag.bag_io.xǁBagWriterǁwrite_batch__mutmut_8: >-
    log times without int64: the only caller (bag_record) passes int64; a list of ints
    becomes int64 and uint64 arrays give the same differences, ints and uint64 casts
  ballplate_bag.bag_io.xǁBagWriterǁwrite_batch__mutmut_10: >-
    as above (asarray without a dtype)
  ballplate_bag.bag_io.xǁBagWriterǁwrite_batch__mutmut_1[35]: >-
    lengths without int64: used only through cumsum, int() and McapFile.add_batch,
    which casts them to int64 itself
  ballplate_bag.bag_io.xǁBagWriterǁwrite_batch__mutmut_18: >-
    publish times without int64: _write_run casts them to uint64 either way
  ballplate_bag.bag_io.xǁBagWriterǁwrite_batch__mutmut_20: >-
    as above (asarray without a dtype)
