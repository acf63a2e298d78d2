// The deformd protocol client for other tools: `import { DeformdClient, HttpApi } from 'deformd-web-client'`.
export { DeformdClient, ProtocolError, PROTOCOL_VERSION } from './client.js';
export { decodeFrame, FrameError, FRAME_DELTA, FRAME_POSITIONS, FRAME_TRIANGLES } from './frames.js';
export { HttpApi, UPLOAD_FORMATS, formatOfFileName, meshIdFromFileName } from './http_api.js';
export { isValidToken, takeTokenFromHash, takeTokenFromUrl, TOKEN_PATTERN, webSocketProtocols } from './token.js';
