"""
Message classes by name and message <-> YAML, as rosidl_runtime_py does it.

The PyPI wheels do not ship ``rosidl_runtime_py``; these are small equivalents of its
``get_message``, ``message_to_yaml``/``message_to_ordereddict`` and ``set_message_fields``
(same field order, truncation, ``'...'`` markers, ``<sequence type: ...>`` abbreviations and
``auto``/``now`` stamp expansion), so ``ros2 topic echo``/``pub`` read and print the same text.
"""
import array
from collections import OrderedDict
import copy
import functools
import importlib
import sys

import numpy
from rosidl_parser import definition
import yaml


def get_message(identifier):
    """Return the message class for ``pkg/msg/Type`` (or ``pkg/Type``); raise ValueError."""
    parts = identifier.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts) or parts[1] != 'msg':
        raise ValueError('The passed message type is invalid')
    try:
        module = importlib.import_module(f'{parts[0]}.{parts[1]}')
        cls = getattr(module, parts[2])
    except (ImportError, AttributeError, ValueError):
        raise ValueError('The passed message type is invalid')
    if not hasattr(cls, 'get_fields_and_field_types'):
        raise ValueError('The passed message type is invalid')
    return cls


def _type_name(value_type):
    if isinstance(value_type, definition.BasicType):
        return value_type.typename
    if isinstance(value_type, definition.AbstractString):
        return 'string'
    if isinstance(value_type, definition.AbstractWString):
        return 'wstring'
    if isinstance(value_type, definition.NamespacedType):
        return '/'.join(value_type.namespaced_name())
    if isinstance(value_type, definition.NamedType):
        return value_type.name
    return 'unknown'


def _abbreviate(value, field_type):
    name = _type_name(field_type.value_type)
    if isinstance(field_type, definition.Array):
        return f'<array type: {name}[{field_type.size}]>'
    if isinstance(field_type, definition.BoundedSequence):
        return f'<sequence type: {name}[{field_type.maximum_size}], length: {len(value)}>'
    if isinstance(field_type, definition.UnboundedSequence):
        return f'<sequence type: {name}, length: {len(value)}>'
    return 'unknown'


def message_to_ordereddict(msg, *, truncate_length=None, no_arr=False, no_str=False):
    """Return the fields of ``msg`` in .msg order as an OrderedDict of plain values."""
    result = OrderedDict()
    for (name, _), field_type in zip(msg.get_fields_and_field_types().items(), msg.SLOT_TYPES):
        result[name] = _convert(getattr(msg, name), field_type, truncate_length, no_arr, no_str)
    return result


def _convert(value, field_type, truncate_length, no_arr, no_str):
    if isinstance(value, bytes):
        text = ''.join(chr(c) for c in value[:truncate_length])
        return text + '...' if truncate_length is not None and len(value) > truncate_length \
            else text
    if isinstance(value, str):
        if no_str:
            return f'<string length: <{len(value)}>>'
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + '...'
        return value
    if isinstance(value, (list, tuple, array.array, numpy.ndarray)):
        if no_arr and field_type is not None:
            return _abbreviate(value, field_type)
        kind = tuple if isinstance(value, tuple) else list
        items = value
        more = truncate_length is not None and len(value) > truncate_length
        if more:
            items = value[:truncate_length]
        items = [_convert(v, None, truncate_length, no_arr, no_str) for v in items]
        return kind(items + ['...'] if more else items)
    if isinstance(value, dict):
        return {_convert(k, None, None, False, False):
                _convert(v, None, truncate_length, no_arr, no_str) for k, v in value.items()}
    if isinstance(value, numpy.number):
        return value.item()
    if isinstance(value, (bool, float, int)):
        return value
    return message_to_ordereddict(
        value, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)


class _Dumper(yaml.Dumper):
    """PyYAML's default dumper plus ros2cli's OrderedDict-as-plain-mapping representer."""


def _represent_ordereddict(dumper, data):
    items = [(dumper.represent_data(k), dumper.represent_data(v)) for k, v in data.items()]
    return yaml.nodes.MappingNode('tag:yaml.org,2002:map', items)


_Dumper.add_representer(OrderedDict, _represent_ordereddict)


def message_to_yaml(msg, *, truncate_length=None, no_arr=False, no_str=False,
                    flow_style=False):
    """Return ``msg`` as the YAML text ``ros2 topic echo`` prints."""
    return yaml.dump(
        message_to_ordereddict(
            msg, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str),
        Dumper=_Dumper, allow_unicode=True, width=sys.maxsize, default_flow_style=flow_style)


def message_to_csv(msg, *, truncate_length=None, no_arr=False, no_str=False):
    """Return ``msg`` as comma-separated values (``ros2 topic echo --csv``)."""
    def text(value, field_type=None):
        if isinstance(value, (list, tuple, array.array, numpy.ndarray)):
            if no_arr and field_type is not None:
                return _abbreviate(value, field_type)
            out = []
            for i, item in enumerate(value):
                if truncate_length is not None and i >= truncate_length:
                    out.append('...')
                    break
                out.append(text(item))
            return ','.join(out)
        if isinstance(value, (bool, bytes, float, int, str, numpy.number)):
            if no_str and isinstance(value, str):
                return f'<string length: <{len(value)}>>'
            if isinstance(value, (bytes, str)) and truncate_length is not None \
                    and len(value) > truncate_length:
                value = value[:truncate_length] + (b'...' if isinstance(value, bytes) else '...')
            return str(value)
        return message_to_csv(value, truncate_length=truncate_length, no_arr=no_arr,
                              no_str=no_str)
    fields = zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES)
    return ','.join(text(getattr(msg, name), field_type) for name, field_type in fields)


def _element_class(field_type):
    if isinstance(field_type, definition.AbstractNestedType) and \
            isinstance(field_type.value_type, definition.NamespacedType):
        value_type = field_type.value_type
        module = importlib.import_module('.'.join(value_type.namespaces))
        return getattr(module, value_type.name)
    return None


def _qualified(cls):
    return f'{cls.__module__}.{cls.__name__}'


def set_message_fields(msg, values, expand_header_auto=False, expand_time_now=False):
    """
    Fill ``msg`` from a dict; return setters for ``auto`` headers and ``now`` stamps.

    Raises AttributeError for an unknown field and TypeError/ValueError for a bad value.
    """
    setters = []

    def fill(target, mapping):
        mapping = copy.deepcopy(mapping)
        if not isinstance(mapping, dict):
            raise TypeError(f"Value '{mapping}' is expected to be a dictionary but is a "
                            f'{type(mapping).__name__}')
        slot_types = dict(zip(target.get_fields_and_field_types(), target.SLOT_TYPES))
        for name, given in mapping.items():
            if name not in slot_types:
                raise AttributeError(
                    f"'{type(target).__name__}' object has no attribute '{name}'")
            current = getattr(target, name)
            kind = type(current)
            if kind is array.array:
                value = array.array(current.typecode, given)
            elif kind is numpy.ndarray:
                value = numpy.array(given, dtype=current.dtype)
            elif type(given) is kind:
                value = given
            elif expand_header_auto and given == 'auto' and \
                    _qualified(kind) == 'std_msgs.msg._header.Header':
                setters.append(functools.partial(setattr, current, 'stamp'))
                continue
            elif expand_time_now and given == 'now' and \
                    _qualified(kind) == 'builtin_interfaces.msg._time.Time':
                setters.append(functools.partial(setattr, target, name))
                continue
            else:
                try:
                    value = kind(given)
                except TypeError:
                    value = kind()
                    fill(value, given)
            element = _element_class(slot_types[name])
            if element is not None:
                value = list(value)
                for i, item in enumerate(value):
                    sub = element()
                    fill(sub, item)
                    value[i] = sub
            setattr(target, name, value)

    fill(msg, values)
    return setters
